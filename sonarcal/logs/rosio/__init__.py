"""Reading ROS 2 logs (MCAP files, rosbag2 folders) and decoding their messages in bulk.

:func:`open_log` opens a log, intact or damaged; :func:`decode_fields` turns a :class:`RawBatch`
into numpy arrays of chosen fields. ``docs/logs.md`` describes what is accepted and promised.
"""

from ._damage import Damage
from ._source import TopicInfo
from .batch import RawBatch
from .cdr.decode import decode_fields, leaf_fields
from .reader import LOG_SIGNATURES, LOG_SUFFIXES, LogFile, open_log, require_topics, topic_names

__all__ = [
    "LOG_SIGNATURES",
    "LOG_SUFFIXES",
    "Damage",
    "LogFile",
    "RawBatch",
    "TopicInfo",
    "decode_fields",
    "leaf_fields",
    "open_log",
    "require_topics",
    "topic_names",
]
