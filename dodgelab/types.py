"""Plain data passed between pipeline stages (dataclasses of numpy arrays).

Conventions (see ``shared/design/architecture.md``): stamps are integer nanoseconds;
world = mocap world, Z up; camera = optical (x right, y down, z forward); poses are
4x4 float64 arrays named ``T_<to>_<from>``; depth in metres as float32, 0 = invalid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: COCO-17 keypoint names in order ("right" is the subject's right).
COCO17: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(COCO17)}
LEFT_WRIST = JOINT_INDEX["left_wrist"]
RIGHT_WRIST = JOINT_INDEX["right_wrist"]
#: Skeleton edges (pairs of COCO-17 indices) for drawing.
COCO17_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (0, 2), (1, 3), (2, 4), (5, 6), (5, 7), (7, 9), (6, 8), (8, 10),
    (5, 11), (6, 12), (11, 12), (11, 13), (13, 15), (12, 14), (14, 16),
)


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics of the colour camera (depth is aligned to it)."""

    width: int
    height: int
    K: np.ndarray  # (3, 3)
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))  # plumb_bob coefficients
    distortion_model: str = "plumb_bob"
    frame_id: str = "camera_color_optical_frame"

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])


@dataclass
class Person2D:
    """One person's 2D keypoints: ``uv`` (17, 2) pixels, ``score`` (17,) in [0, 1]."""

    track_id: int
    uv: np.ndarray
    score: np.ndarray


@dataclass
class Keypoints2D:
    """2D keypoints of every person seen in the image stamped ``stamp_ns``."""

    stamp_ns: int
    persons: list[Person2D]
    latency_ms: float = 0.0  # inference latency reported by the estimator (0 if unknown)


@dataclass
class RgbdFrame:
    """A colour image and the depth aligned to it, with the camera pose at the stamp."""

    stamp_ns: int
    rgb: np.ndarray | None  # (H, W, 3) uint8, RGB order
    depth_m: np.ndarray | None  # (H, W) float32 metres, 0 = invalid
    camera: CameraModel | None
    T_world_cam: np.ndarray | None  # (4, 4), None when no pose covers the stamp
    keypoints: Keypoints2D | None = None  # recorded keypoints for this image, if any
    index: int = 0
    #: (media type, bytes) of a JPEG/PNG colour image as the log carries it (views pass it on)
    rgb_encoded: tuple[str, bytes] | None = None
    #: the recorded 16-bit millimetre PNG of a ``compressedDepth`` depth (header stripped),
    #: a view of the message's bytes (views pass it on); None for any other depth
    depth_png: memoryview | None = None


@dataclass
class PoseTrack:
    """A time series of rigid poses: ``t_ns`` (N,) int64, ``p`` (N, 3), ``q`` (N, 4) xyzw."""

    name: str
    t_ns: np.ndarray
    p: np.ndarray
    q: np.ndarray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class ReleaseCandidate:
    """A possible release at ``t_release_s`` with its ballistic initial state (eq. 2).

    Times are float seconds relative to the trial start (``Recording.t0_ns``).
    ``survival_s`` is T_s^{t_L}: from release until the predicted projectile reaches the
    floor (or the prediction horizon). ``created_s`` is the perception time at which it
    was produced (Ours-NoTemporal keeps only those from the latest step).
    """

    t_release_s: float
    p0: np.ndarray  # (3,) world
    v0: np.ndarray  # (3,) world
    survival_s: float
    created_s: float
    person_id: int = 0
    joint: int = RIGHT_WRIST


@dataclass
class UavState:
    """Simulated or recorded UAV state at time ``t`` (s, trial-relative)."""

    t: float
    p: np.ndarray  # (3,)
    v: np.ndarray  # (3,)
    a: np.ndarray  # (3,)
