"""Every topic name, frame name and message type the product reads or writes by default: their
one home.

The inputs are what ``simulate`` writes and ``extract`` and ``convert`` read unless told otherwise
(SPEC §3, docs/formats.md); the outputs are the topics of a grids file written by ``convert``.
"""

from __future__ import annotations

# a robot's log, and what simulate writes
RANGE_TOPIC = "/sonar/range"
ODOM_TOPIC = "/odom"
CONTACT_TOPIC = "/bumper/contact"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TRUE_POSE_TOPIC = "/ground_truth/pose"
TRUE_MAP_TOPIC = "/ground_truth/map"
RING_RANGE_GLOB = "/sonar/*"  # a simulated ring: transducer i publishes on /sonar/<i>


# a RosAria-style ROS 1 bag (what simulate --format ros1-pointcloud writes)
ROSARIA_SONAR_TOPIC = "/RosAria/sonar"
ROSARIA_POSE_TOPIC = "/RosAria/pose"
ROSARIA_BUMPER_TOPIC = "/RosAria/bumper_state"
POINT_CONTACT_TOPIC = "/bumper"

# frames (REP 105), where a log names none
BASE_FRAME = "base_link"
ODOM_FRAME = "odom"
MAP_FRAME = "map"


def ring_range_topic(transducer: int) -> str:
    """The Range topic of a simulated ring's transducer ``transducer``: ``/sonar/<i>``."""
    return f"/sonar/{transducer}"


# a grids file: what convert writes besides /tf, /tf_static and the copied ground truth
GRIDS_PREFIX = "/sonarcal/"
SENSOR_GRID_TOPIC = GRIDS_PREFIX + "sensor_grid"
LOCAL_MAP_TOPIC = GRIDS_PREFIX + "local_map"
MAP_TOPIC = GRIDS_PREFIX + "map"

# message types
RANGE_TYPE = "sensor_msgs/msg/Range"
POINTCLOUD_TYPE = "sensor_msgs/msg/PointCloud"  # a ring, point i = transducer i (RosAria)
POINTCLOUD2_TYPE = "sensor_msgs/msg/PointCloud2"
SONAR_ARRAY_TYPE = "p2os_msgs/msg/SonarArray"  # a ring, ranges[i] = transducer i (p2os)
RING_TYPES = (POINTCLOUD_TYPE, POINTCLOUD2_TYPE, SONAR_ARRAY_TYPE)
ODOM_TYPE = "nav_msgs/msg/Odometry"
GRID_TYPE = "nav_msgs/msg/OccupancyGrid"
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
POINT_TYPE = "geometry_msgs/msg/PointStamped"
BUMPER_STATE_TYPES = ("rosaria_phi/msg/BumperState", "rosaria/msg/BumperState")  # RosAria


def natural_key(name: str) -> tuple[str, int]:
    """Sort key putting ``/sonar/2`` before ``/sonar/10`` (and ``sonar_2`` before ``sonar_10``)."""
    head = name.rstrip("0123456789")
    return head, int(name[len(head) :] or -1)
