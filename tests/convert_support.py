"""Shared pieces of the convert tests: a model with a known grid, hand-written logs, decoding."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from sonarcal.core.grid import Grid
from sonarcal.core.samples import SensorLimits
from sonarcal.logs.rosio.mcap.writer import LogWriter
from sonarcal.models.baselines import GaussianModel, GaussianParameters, HistogramModel, PriorModel
from sonarcal.models.modelfile import Predictor, TrainedModel
from sonarcal.models.network import RBFNetwork
from sonarcal.models.rangestats import InputAxis
from sonarcal.models.support import FusionPolicy

S = 10**9
T0 = 1_700_000_000 * S
SENSOR = SensorLimits(0.2, 3.0, 0.5)


def known_grid_model(
    grid_probs: np.ndarray, *, resolution: float = 0.25
) -> tuple[TrainedModel, float]:
    """A model whose network outputs exactly ``grid_probs`` (c, c) for one reading.

    Five hidden units over 0.2–3 m sit at −1.2, 0.2, 1.6, 3.0, 4.4 m; only the unit at 1.6 m has
    weights (``grid_probs − 0.5``), so a reading of 1.6 m (activation exactly 1) gives the grid.

    Returns:
        ``(model, reading)``: the model and the range that gives ``grid_probs``.
    """
    cells = grid_probs.shape[0]
    grid = Grid(cells, resolution)
    hidden = 5
    axis = InputAxis(SENSOR.min_range, SENSOR.max_range, hidden)
    centres = axis.low + np.arange(hidden) * axis.spacing
    weights = np.zeros((hidden, cells, cells))
    weights[2] = grid_probs - 0.5
    net = RBFNetwork.from_parameters(
        axis, grid, centres, np.full(hidden, 0.5 * axis.spacing), weights, hidden=hidden
    )
    params = GaussianParameters(0.05, 0.02, 0.3, 0.9, 0.1, 0.01)
    baselines: dict[str, Predictor] = {
        "gaussian": GaussianModel.from_parameters(params, grid, SENSOR),
        "histogram": HistogramModel.from_parameters(
            np.array([SENSOR.min_range, SENSOR.max_range]),
            np.full((3, cells, cells), 0.3),
            grid,
            SENSOR,
        ),
        "prior": PriorModel.for_grid(grid),
    }
    meta = {"seed": 0, "network": {"hyper_parameters": net.hyper_parameters(), "ridge": 0.0}}
    everywhere = FusionPolicy(np.ones((cells, cells), bool), no_echo=True, novelty_window=0)
    return TrainedModel(grid, SENSOR, net, baselines, meta, everywhere), float(centres[2])


def write_log(
    path: Path,
    *,
    odometry: Sequence[tuple[float, float, float, float]],
    readings: Sequence[tuple[float, float]],
    mount: tuple[float, float, float] | None = (0.25, 0.0, 0.0),
    sensor_frame: str = "sonar",
) -> Path:
    """A log of ``/odom`` (t s, x, y, yaw), ``/sonar/range`` (t s, range m) and the mount."""
    with path.open("wb") as stream:
        writer = LogWriter(stream)
        t = writer.typestore.types

        def header(time_ns: int, frame: str) -> Any:
            stamp = t["builtin_interfaces/msg/Time"](sec=time_ns // S, nanosec=time_ns % S)
            return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

        def quaternion(yaw: float) -> Any:
            return t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            )

        messages: list[tuple[int, str, str, Any]] = []
        if mount is not None:
            v3 = t["geometry_msgs/msg/Vector3"]
            tf = t["geometry_msgs/msg/TransformStamped"](
                header=header(T0, "base_link"),
                child_frame_id=sensor_frame,
                transform=t["geometry_msgs/msg/Transform"](
                    translation=v3(x=mount[0], y=mount[1], z=0.2), rotation=quaternion(mount[2])
                ),
            )
            messages.append(
                (T0, "/tf_static", "tf2_msgs/msg/TFMessage", t["tf2_msgs/msg/TFMessage"]([tf]))
            )
        for time_s, x, y, yaw in odometry:
            ns = T0 + round(time_s * S)
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=quaternion(yaw)
            )
            v3 = t["geometry_msgs/msg/Vector3"]
            twist = t["geometry_msgs/msg/Twist"](
                linear=v3(x=0.0, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)
            )
            odom = t["nav_msgs/msg/Odometry"](
                header=header(ns, "odom"),
                child_frame_id="base_link",
                pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=twist, covariance=np.zeros(36)
                ),
            )
            messages.append((ns, "/odom", "nav_msgs/msg/Odometry", odom))
        for time_s, value in readings:
            ns = T0 + round(time_s * S)
            msg = t["sensor_msgs/msg/Range"](
                header=header(ns, sensor_frame),
                radiation_type=0,
                field_of_view=SENSOR.field_of_view,
                min_range=SENSOR.min_range,
                max_range=SENSOR.max_range,
                range=value,
                variance=0.0,
            )
            messages.append((ns, "/sonar/range", "sensor_msgs/msg/Range", msg))
        for ns, topic, msgtype, msg in sorted(messages, key=lambda m: m[0]):
            channel = writer.channel(topic, msgtype, latched=topic == "/tf_static")
            writer.write(channel, [ns], [writer.serialize(msg, msgtype)])
        writer.finish()
    return path


def read_messages(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of a log by topic, decoded with rosbags: ``{topic: [(log time, msg)]}``."""
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path]) as reader:
        for connection, time_ns, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((time_ns, msg))
    return out


def grid_value(msg: Any, x: float, y: float) -> int:
    """The OccupancyGrid value of the cell holding point (x, y) of its frame (axis-aligned)."""
    info = msg.info
    col = math.floor((x - info.origin.position.x) / info.resolution)
    row = math.floor((y - info.origin.position.y) / info.resolution)
    assert 0 <= col < info.width, (x, y)
    assert 0 <= row < info.height, (x, y)
    return int(np.asarray(msg.data)[row * info.width + col])
