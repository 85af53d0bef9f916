"""Perception: PAPT (§III-A) — keypoint depth, 3D lifting, wrist splines, release candidates.

``keypoints/`` holds the 2D keypoint sources (recorded topic, RTMPose ONNX).
"""

from dodgelab.perception.depth import DepthResult, DepthTemporalGate, back_project, window_depth
from dodgelab.perception.papt import (
    JointKinematics,
    Papt,
    PerceptionOutput,
    Person3D,
    predict,
    predict_velocity,
    survival_time,
)
from dodgelab.perception.spline import SmoothingSpline

__all__ = [
    "DepthResult", "DepthTemporalGate", "JointKinematics", "Papt", "PerceptionOutput",
    "Person3D", "SmoothingSpline", "back_project", "predict", "predict_velocity",
    "survival_time", "window_depth",
]
