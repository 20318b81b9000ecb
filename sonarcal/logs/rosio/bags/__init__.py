"""Bags: which files a rosbag2 folder holds (``folders``), its ``.db3`` files read with SQL
(``db3``), and ROS 1 bags through rosbags, re-encoded as CDR (``ros1``)."""

from .db3 import Db3Source
from .folders import BagFiles, bag_files
from .ros1 import Ros1BagSource

__all__ = ["BagFiles", "Db3Source", "Ros1BagSource", "bag_files"]
