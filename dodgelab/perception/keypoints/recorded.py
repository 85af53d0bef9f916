"""``recorded``: the 2D keypoints the onboard estimator published in the log."""

from __future__ import annotations

from dodgelab.perception.keypoints.base import KeypointSource
from dodgelab.types import Keypoints2D, RgbdFrame


class RecordedKeypoints(KeypointSource):
    """Return the keypoints the reader attached to the frame (matched by image stamp).

    ``None`` when the frame has no keypoints message or the message lists nobody, so
    "no detection" means the same for every source. Track ids are the log's own.
    """

    name = "recorded"

    def __call__(self, frame: RgbdFrame) -> Keypoints2D | None:
        kp = frame.keypoints
        if kp is None or not kp.persons:
            return None
        return kp
