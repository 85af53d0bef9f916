"""2D keypoint sources: ``recorded`` (the log's topic) and ``rtmpose`` (ONNX), plus plugins.

Use :func:`get_keypoint_source` to build one by name; every source is a
:class:`KeypointSource`: ``source(frame) -> Keypoints2D | None`` and ``source.reset()``.
The ONNX sources import onnxruntime only when built.
"""

from dodgelab.perception.keypoints.base import KeypointSource, is_keypoint_source
from dodgelab.perception.keypoints.recorded import RecordedKeypoints
from dodgelab.perception.keypoints.registry import (
    ENTRY_POINT_GROUP,
    available_keypoint_sources,
    get_keypoint_source,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "KeypointSource",
    "RecordedKeypoints",
    "available_keypoint_sources",
    "get_keypoint_source",
    "is_keypoint_source",
]
