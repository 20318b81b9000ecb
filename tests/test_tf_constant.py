"""A transform on ``/tf`` that never changes (a RosAria-style sonar mount) is a static mount; one
that changes is not, and a mount taken from it before it changed is reported."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.labels.extract import ExtractOptions, extract_samples
from sonarcal.logs.stream import SensorFrames
from sonarcal.logs.tf import StaticTree
from sonarcal.report.info import LogDescription, describe
from tests.test_extract import FREE_1, FREE_2, HIT_1, _cells, write_robot_bag

S = 10**9
Message = tuple[str, str, int, Any]


def _options() -> ExtractOptions:
    return ExtractOptions(
        range_topic="/robot/sonar_front", odom_topic="/wheel_odom", contact_topic="/bumper"
    )


def _odom_tf(t: Any, odom: Any, time_ns: int) -> Any:
    """odom → base_link as a driver publishes it on /tf beside its odometry."""
    p = odom.pose.pose
    v3 = t["geometry_msgs/msg/Vector3"]
    return t["geometry_msgs/msg/TransformStamped"](
        header=odom.header,
        child_frame_id="base_link",
        transform=t["geometry_msgs/msg/Transform"](
            translation=v3(x=p.position.x, y=p.position.y, z=0.0), rotation=p.orientation
        ),
    )


def _mount_on_tf(*, move_at: int | None = None) -> Any:
    """An edit for :func:`write_robot_bag`: the /tf_static mount republished on /tf with each
    odometry message (with odom → base_link); from ``move_at`` (ns) the sonar turns by 0.3 rad."""

    def edit(messages: list[Message], t: Any) -> list[Message]:
        (static,) = [m for m in messages if m[0] == "/tf_static"]
        mount = static[3].transforms
        out: list[Message] = []
        for topic, msgtype, time_ns, msg in messages:
            if topic == "/tf_static":
                continue
            out.append((topic, msgtype, time_ns, msg))
            if topic == "/wheel_odom":
                transforms = [*mount, _odom_tf(t, msg, time_ns)]
                if move_at is not None and time_ns >= move_at:
                    turned = t["geometry_msgs/msg/Quaternion"](
                        x=0.0, y=0.0, z=math.sin(0.15), w=math.cos(0.15)
                    )
                    last = mount[1]
                    transforms[1] = t["geometry_msgs/msg/TransformStamped"](
                        header=last.header,
                        child_frame_id=last.child_frame_id,
                        transform=t["geometry_msgs/msg/Transform"](
                            translation=last.transform.translation, rotation=turned
                        ),
                    )
                tf = t["tf2_msgs/msg/TFMessage"](transforms=transforms)
                out.append(("/tf", "tf2_msgs/msg/TFMessage", time_ns, tf))
        return out

    return edit


def test_a_constant_tf_mount_gives_the_same_samples_as_tf_static(tmp_path: Path) -> None:
    static = extract_samples([write_robot_bag(tmp_path / "static")], _options())
    on_tf = extract_samples([write_robot_bag(tmp_path / "tf", edit=_mount_on_tf())], _options())
    np.testing.assert_array_equal(on_tf.samples.labels, static.samples.labels)
    assert _cells(on_tf.samples.labels[0], 0) == FREE_1
    assert _cells(on_tf.samples.labels[0], 1) == HIT_1
    assert _cells(on_tf.samples.labels[1], 0) == FREE_2
    assert on_tf.warnings == []


def test_info_lists_the_constant_tf_transforms(tmp_path: Path) -> None:
    info = describe(write_robot_bag(tmp_path / "tf", edit=_mount_on_tf()))
    assert isinstance(info, LogDescription)
    assert [(e.parent, e.child, e.x) for e in info.tf_constant] == [
        ("sonar_mount", "sonar_front", 0.05),
        ("base_link", "sonar_mount", 0.1),
    ]  # by child; not odom → base_link, which moves
    assert info.tf_static == ()


def test_a_tf_mount_that_changes_is_not_static(tmp_path: Path) -> None:
    bag = write_robot_bag(tmp_path / "tf", edit=_mount_on_tf(move_at=1_700_000_006 * S))
    result = extract_samples([bag], _options())
    assert _cells(result.samples.labels[0], 1) == {(8, 13)}  # the body origin: x = 1.25 m
    assert result.warnings == [
        "sensor frame 'sonar_front' is placed only by a /tf transform that changes over the "
        "log (a moving sensor is not supported); assumed at the body origin facing forward"
    ]


def test_a_mount_used_before_its_tf_changed_is_reported() -> None:
    tree, sensors = StaticTree(), SensorFrames()
    tree.add_tf("base_link", "sonar", np.array([0.1, 0.0, 0.0]))
    sensors.index(np.array(["sonar"]))
    assert sensors.need_tf(tree, "base_link")  # mounted through /tf: watched for a change
    np.testing.assert_array_equal(sensors.resolve(tree, "base_link"), [[0.1, 0.0, 0.0]])
    assert sensors.moved(tree, "base_link") == set()
    tree.add_tf("base_link", "sonar", np.array([0.1, 0.0, 0.3]))
    assert sensors.moved(tree, "base_link") == {"sonar"}


def test_a_frame_placed_by_tf_static_needs_no_tf_even_before_it_is_mounted() -> None:
    """extract decodes /tf only while it may still place a sensor (not for tf_static's)."""
    tree, sensors = StaticTree(), SensorFrames()
    assert sensors.need_tf(tree, "base_link")  # no frame seen yet
    tree.add("base_link", "sonar", np.array([0.1, 0.0, 0.0]))
    sensors.index(np.array(["sonar"]))
    assert not sensors.need_tf(tree, "base_link")
    sensors.index(np.array(["sonar_right"]))  # placed by nothing yet: /tf may place it
    assert sensors.need_tf(tree, "base_link")


def test_tf_edges_are_static_until_they_change() -> None:
    tree = StaticTree()
    tree.add_tf("base_link", "sonar", np.array([0.1, 0.0, 0.5]))
    tree.add_tf("odom", "base_link", np.array([0.0, 0.0, 0.0]))
    tree.add_tf("base_link", "sonar", np.array([0.1, 0.0, 0.5 + 2 * math.pi]))  # the same angle
    tree.add_tf("odom", "base_link", np.array([1.0, 0.0, 0.0]))
    assert tree.varying == {"base_link"}
    assert tree.pose("sonar", "base_link") == pytest.approx([0.1, 0.0, 0.5])
    assert tree.pose("base_link", "odom") is None
    tree.add_tf("odom", "base_link", np.array([0.0, 0.0, 0.0]))  # dynamic for good
    assert tree.pose("base_link", "odom") is None
    tree.add("base_link", "sonar", np.array([0.2, 0.0, 0.0]))  # /tf_static wins over /tf
    tree.add_tf("base_link", "sonar", np.array([0.3, 0.0, 0.0]))
    assert tree.pose("sonar", "base_link") == pytest.approx([0.2, 0.0, 0.0])
    assert not tree.via_tf("sonar")
