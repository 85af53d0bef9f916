"""Reading and writing recordings: roles, one time-ordered pass, ROS messages to numpy."""

from dodgelab.log.reader import GroundTruth, Recording, RecordingData, open_recording
from dodgelab.log.topics import ROLES

__all__ = ["ROLES", "GroundTruth", "Recording", "RecordingData", "open_recording"]
