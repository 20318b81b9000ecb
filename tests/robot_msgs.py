"""Message definitions of robot stacks that rosbags' stores lack (contact types of SPEC "extract").

The texts are those of the packages' ``.msg`` files; :func:`robot_typestore` adds them to a distro.
"""

from __future__ import annotations

from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MSGS = {
    "irobot_create_msgs/msg/HazardDetection": """
uint8 BACKUP_LIMIT=0
uint8 BUMP=1
uint8 CLIFF=2
uint8 STALL=3
uint8 WHEEL_DROP=4
uint8 OBJECT_PROXIMITY=5
std_msgs/Header header
uint8 type
""",
    "irobot_create_msgs/msg/HazardDetectionVector": """
std_msgs/Header header
irobot_create_msgs/HazardDetection[] detections
""",
    "kobuki_ros_interfaces/msg/BumperEvent": """
uint8 LEFT   = 0
uint8 CENTER = 1
uint8 RIGHT  = 2
uint8 RELEASED = 0
uint8 PRESSED  = 1
uint8 bumper
uint8 state
""",
    "gazebo_msgs/msg/ContactState": """
string info
string collision1_name
string collision2_name
geometry_msgs/Wrench[] wrenches
geometry_msgs/Wrench total_wrench
geometry_msgs/Vector3[] contact_positions
geometry_msgs/Vector3[] contact_normals
float64[] depths
""",
    "gazebo_msgs/msg/ContactsState": """
std_msgs/Header header
gazebo_msgs/ContactState[] states
""",
}


def robot_typestore(store: Stores = Stores.ROS2_JAZZY) -> Any:
    """A distro's typestore plus the contact types above."""
    typestore = get_typestore(store)
    for name, text in MSGS.items():
        typestore.register(get_types_from_msg(text, name))
    return typestore
