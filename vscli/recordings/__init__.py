"""Recordings: read and write RGB-D sequences with ground truth.

Readers for TUM RGB-D folders, ROS 1 bags, ROS 2 bags (sqlite3 and mcap storage) and plain MCAP
files all return a :class:`Sequence`; :func:`write_sequence` writes one in any of these formats.
Formats, topic names and defaults: ``docs/recordings.md``.
"""

from __future__ import annotations

from vscli.recordings.bags import read_poses
from vscli.recordings.config import RecordingConfig
from vscli.recordings.io import FORMATS, detect_format, open_sequence, sequence_info, write_sequence
from vscli.recordings.sequence import CameraIntrinsics, Frame, PoseTrack, Sequence, Target, TwistTrack
from vscli.recordings.target import default_features, load_target, write_target
from vscli.recordings.timing import associate, format_stamp, parse_stamp
from vscli.recordings.tum import read_pose_file, read_twist_file, write_pose_file

__all__ = [
    "FORMATS",
    "CameraIntrinsics",
    "Frame",
    "PoseTrack",
    "RecordingConfig",
    "Sequence",
    "Target",
    "TwistTrack",
    "associate",
    "default_features",
    "detect_format",
    "format_stamp",
    "load_target",
    "open_sequence",
    "parse_stamp",
    "read_pose_file",
    "read_poses",
    "read_twist_file",
    "sequence_info",
    "write_pose_file",
    "write_sequence",
    "write_target",
]
