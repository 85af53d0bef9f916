"""Build ROS 2 message objects (rosbags dataclasses) from numpy data.

The inverse of :mod:`dodgelab.log.decode`. Used by the synthetic-recording writer,
the outputs writer and the tests.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from dodgelab.log.typestore import base_typestore
from dodgelab.types import CameraModel, Keypoints2D, ReleaseCandidate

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
RELEASE_CANDIDATE = "dodgelab_msgs/msg/ReleaseCandidate"
FLOAT64 = "std_msgs/msg/Float64"
MARKER = "visualization_msgs/msg/Marker"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"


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
        import cv2  # only compressed images need it (kept off the start-up path)

        ok, buf = cv2.imencode("." + ("jpg" if fmt == "jpeg" else fmt),
                               cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        assert ok
        return self.T[COMPRESSED_IMAGE](header=self.header(t_ns, frame_id),
                                        format=f"rgb8; {fmt} compressed bgr8",
                                        data=np.frombuffer(buf.tobytes(), np.uint8))

    def compressed_depth(self, t_ns: int, frame_id: str, depth_mm: np.ndarray) -> Any:
        """``compressedDepth`` CompressedImage: 12-byte header then a 16-bit PNG."""
        import cv2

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
            track_id=int(p.track_id), u=np.ascontiguousarray(p.uv[:, 0], np.float32),
            v=np.ascontiguousarray(p.uv[:, 1], np.float32),
            score=np.ascontiguousarray(p.score, np.float32))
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

    # -- outputs (appended for dodgelab.export.outputs_mcap) ----------------
    def duration(self, dt_ns: int) -> Any:
        """builtin_interfaces/Duration of ``dt_ns`` ≥ 0 nanoseconds."""
        dt_ns = max(int(dt_ns), 0)
        return self.T["builtin_interfaces/msg/Duration"](sec=dt_ns // 10**9,
                                                          nanosec=dt_ns % 10**9)

    def color(self, rgba: tuple[float, float, float, float]) -> Any:
        """std_msgs/ColorRGBA from components in [0, 1]."""
        r, g, b, a = (float(x) for x in rgba)
        return self.T["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=a)

    def float64(self, value: float) -> Any:
        """std_msgs/Float64."""
        return self.T[FLOAT64](data=float(value))

    def release_candidate(self, t0_ns: int, c: ReleaseCandidate) -> Any:
        """dodgelab_msgs/ReleaseCandidate; ``t_release`` = ``t0_ns + c.t_release_s``."""
        return self.T[RELEASE_CANDIDATE](
            t_release=self.time(t0_ns + round(c.t_release_s * 1e9)),
            person_id=int(c.person_id), joint=int(c.joint),
            p0=self.point(np.asarray(c.p0, float).reshape(3)),
            v0=self.vector3(np.asarray(c.v0, float).reshape(3)),
            survival_s=float(c.survival_s))

    def candidates(self, t_ns: int, t0_ns: int, cands: list[ReleaseCandidate],
                   ivory: tuple[float, float, float], frame_id: str = "world") -> Any:
        """dodgelab_msgs/Candidates with the ivory coefficients ``(alpha, beta, gamma)``."""
        a, b, g = (float(x) for x in ivory)
        return self.T[CANDIDATES](header=self.header(t_ns, frame_id), alpha=a, beta=b, gamma=g,
                                  candidates=[self.release_candidate(t0_ns, c) for c in cands])

    def marker(self, t_ns: int, ns: str, mid: int, mtype: int, *, action: int = 0,
               points: np.ndarray | None = None, position: np.ndarray | None = None,
               scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
               rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
               lifetime_ns: int = 0, frame_id: str = "world", text: str = "") -> Any:
        """visualization_msgs/Marker (``mtype``: Marker.SPHERE=2, LINE_STRIP=4, ...).

        ``position`` sets the pose (identity orientation), ``points`` the point list;
        ``lifetime_ns`` 0 means forever (ROS convention).
        """
        T = self.T
        P = T["geometry_msgs/msg/Point"]  # from plain floats: ~5x faster than self.point
        pts = [] if points is None else [
            P(x=x, y=y, z=z) for x, y, z in np.asarray(points, float).reshape(-1, 3).tolist()]
        x, y, z = (0.0, 0.0, 0.0) if position is None else \
            np.asarray(position, float).reshape(3).tolist()
        empty = np.zeros(0, np.uint8)
        return T[MARKER](
            header=self.header(t_ns, frame_id), ns=ns, id=int(mid), type=int(mtype),
            action=int(action),
            pose=T["geometry_msgs/msg/Pose"](
                position=P(x=x, y=y, z=z),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            scale=T["geometry_msgs/msg/Vector3"](*(float(v) for v in scale)),
            color=self.color(rgba), lifetime=self.duration(lifetime_ns), frame_locked=False,
            points=pts, colors=[], texture_resource="",
            texture=T[COMPRESSED_IMAGE](header=self.header(0, ""), format="", data=empty),
            uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=empty),
            mesh_use_embedded_materials=False)

    def marker_array(self, markers: list[Any]) -> Any:
        """visualization_msgs/MarkerArray."""
        return self.T[MARKER_ARRAY](markers=markers)
