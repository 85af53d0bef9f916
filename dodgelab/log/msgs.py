"""Build ROS 2 message objects (rosbags dataclasses) from numpy data.

The inverse of :mod:`dodgelab.log.decode`. Used by the synthetic-recording writer,
the outputs writer and the tests.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from rosbags.typesys.store import Typestore

from dodgelab.log.typestore import base_typestore
from dodgelab.types import CameraModel, Keypoints2D

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
KEYPOINTS_2D = "dodgelab_msgs/msg/Keypoints2D"
JOINTS_3D = "dodgelab_msgs/msg/Joints3D"
RELEASE_EVENT = "dodgelab_msgs/msg/ReleaseEvent"
PROJECTILE_STATE = "dodgelab_msgs/msg/ProjectileState"
CANDIDATES = "dodgelab_msgs/msg/Candidates"
EVENT = "dodgelab_msgs/msg/Event"
PATH = "nav_msgs/msg/Path"


class MsgFactory:
    """Constructors for the messages dodgelab writes, bound to one type store."""

    def __init__(self, ts: Typestore | None = None) -> None:
        self.ts = ts or base_typestore()
        self.T = self.ts.types

    # -- basics -----------------------------------------------------------
    def time(self, t_ns: int) -> Any:
        t_ns = int(t_ns)
        return self.T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)

    def header(self, t_ns: int, frame_id: str) -> Any:
        return self.T["std_msgs/msg/Header"](stamp=self.time(t_ns), frame_id=frame_id)

    def point(self, p: np.ndarray) -> Any:
        return self.T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2]))

    def vector3(self, v: np.ndarray) -> Any:
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quaternion(self, q_xyzw: np.ndarray) -> Any:
        q = q_xyzw
        return self.T["geometry_msgs/msg/Quaternion"](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def pose(self, p: np.ndarray, q_xyzw: np.ndarray) -> Any:
        return self.T["geometry_msgs/msg/Pose"](position=self.point(p),
                                                 orientation=self.quaternion(q_xyzw))

    # -- sensors ----------------------------------------------------------
    def image(self, t_ns: int, frame_id: str, array: np.ndarray, encoding: str) -> Any:
        """sensor_msgs/Image from an array; ``encoding`` rgb8, bgr8, mono8, 16UC1 or 32FC1."""
        a = np.ascontiguousarray(array)
        h, w = a.shape[:2]
        data = a.view(np.uint8).reshape(-1)
        return self.T[IMAGE](header=self.header(t_ns, frame_id), height=h, width=w,
                             encoding=encoding, is_bigendian=0, step=int(a.strides[0]),
                             data=data)

    def compressed_image(self, t_ns: int, frame_id: str, rgb: np.ndarray,
                         fmt: str = "jpeg") -> Any:
        """sensor_msgs/CompressedImage (``jpeg`` or ``png``) from an RGB array."""
        ok, buf = cv2.imencode("." + ("jpg" if fmt == "jpeg" else fmt),
                               cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        assert ok
        return self.T[COMPRESSED_IMAGE](header=self.header(t_ns, frame_id),
                                        format=f"rgb8; {fmt} compressed bgr8",
                                        data=np.frombuffer(buf.tobytes(), np.uint8))

    def compressed_depth(self, t_ns: int, frame_id: str, depth_mm: np.ndarray) -> Any:
        """``compressedDepth`` CompressedImage: 12-byte header then a 16-bit PNG."""
        ok, buf = cv2.imencode(".png", depth_mm.astype(np.uint16))
        assert ok
        header = np.zeros(12, np.uint8)  # format enum + 2 float32 (unused for 16UC1)
        data = np.concatenate([header, np.frombuffer(buf.tobytes(), np.uint8)])
        return self.T[COMPRESSED_IMAGE](header=self.header(t_ns, frame_id),
                                        format="16UC1; compressedDepth png", data=data)

    def camera_info(self, t_ns: int, cam: CameraModel) -> Any:
        K = np.asarray(cam.K, float)
        P = np.zeros((3, 4))
        P[:, :3] = K
        return self.T[CAMERA_INFO](
            header=self.header(t_ns, cam.frame_id), height=cam.height, width=cam.width,
            distortion_model=cam.distortion_model, d=np.asarray(cam.D, float),
            k=K.reshape(-1), r=np.eye(3).reshape(-1), p=P.reshape(-1),
            binning_x=0, binning_y=0,
            roi=self.T["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

    def pose_stamped(self, t_ns: int, frame_id: str, p: np.ndarray, q_xyzw: np.ndarray) -> Any:
        return self.T[POSE_STAMPED](header=self.header(t_ns, frame_id), pose=self.pose(p, q_xyzw))

    def transform_stamped(self, t_ns: int, parent: str, child: str, p: np.ndarray,
                          q_xyzw: np.ndarray) -> Any:
        tr = self.T["geometry_msgs/msg/Transform"](translation=self.vector3(p),
                                                    rotation=self.quaternion(q_xyzw))
        return self.T[TRANSFORM_STAMPED](header=self.header(t_ns, parent),
                                         child_frame_id=child, transform=tr)

    def tf_message(self, transforms: list[Any]) -> Any:
        return self.T[TF_MESSAGE](transforms=transforms)

    def point_stamped(self, t_ns: int, frame_id: str, p: np.ndarray) -> Any:
        return self.T[POINT_STAMPED](header=self.header(t_ns, frame_id), point=self.point(p))

    def odometry(self, t_ns: int, frame_id: str, child: str, p: np.ndarray,
                 q_xyzw: np.ndarray, v: np.ndarray | None = None) -> Any:
        T = self.T
        cov = np.zeros(36)
        twist = T["geometry_msgs/msg/Twist"](linear=self.vector3(v if v is not None
                                                                  else np.zeros(3)),
                                             angular=self.vector3(np.zeros(3)))
        return T[ODOMETRY](
            header=self.header(t_ns, frame_id), child_frame_id=child,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(p, q_xyzw),
                                                           covariance=cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov))

    # -- dodgelab_msgs ----------------------------------------------------
    def keypoints2d(self, kp: Keypoints2D, frame_id: str = "camera_color_optical_frame",
                    layout: str = "coco17") -> Any:
        T = self.T
        persons = [T["dodgelab_msgs/msg/Person2D"](
            track_id=int(p.track_id), u=np.asarray(p.uv[:, 0], np.float32),
            v=np.asarray(p.uv[:, 1], np.float32), score=np.asarray(p.score, np.float32))
            for p in kp.persons]
        return T[KEYPOINTS_2D](header=self.header(kp.stamp_ns, frame_id), layout=layout,
                               inference_ms=float(kp.latency_ms), persons=persons)

    def joints3d(self, t_ns: int, persons: list[tuple[int, np.ndarray, np.ndarray]],
                 frame_id: str = "world", layout: str = "coco17") -> Any:
        """``persons``: ``(track_id, joints (J, 3), valid (J,))`` tuples."""
        T = self.T
        out = [T["dodgelab_msgs/msg/Person3D"](
            track_id=int(tid), joints=[self.point(j) for j in np.asarray(J, float)],
            valid=np.asarray(valid, bool)) for tid, J, valid in persons]
        return T[JOINTS_3D](header=self.header(t_ns, frame_id), layout=layout, persons=out)

    def release_event(self, t_ns: int, person_id: int, hand: str, p: np.ndarray,
                      v: np.ndarray) -> Any:
        return self.T[RELEASE_EVENT](header=self.header(t_ns, "world"), person_id=int(person_id),
                                     hand=hand, position=self.point(p), velocity=self.vector3(v))

    def projectile_state(self, t_ns: int, p: np.ndarray, v: np.ndarray, in_flight: bool,
                         in_view: bool) -> Any:
        return self.T[PROJECTILE_STATE](header=self.header(t_ns, "world"),
                                        position=self.point(p), velocity=self.vector3(v),
                                        in_flight=bool(in_flight), in_view=bool(in_view))

    def event(self, t_ns: int, name: str, detail: str = "") -> Any:
        return self.T[EVENT](header=self.header(t_ns, "world"), name=name, detail=detail)

    def path(self, t_ns: int, positions: np.ndarray, stamps_ns: np.ndarray,
             frame_id: str = "world") -> Any:
        """nav_msgs/Path of positions (identity orientation)."""
        q = np.array([0.0, 0.0, 0.0, 1.0])
        poses = [self.pose_stamped(int(s), frame_id, p, q)
                 for s, p in zip(stamps_ns, positions, strict=True)]
        return self.T[PATH](header=self.header(t_ns, frame_id), poses=poses)
