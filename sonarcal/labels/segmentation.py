"""Sense-and-drive segmentation: time-ordered readings, odometry and contacts into samples.

Pure numpy, no I/O, streaming: :meth:`SampleBuilder.feed` takes the next stretch of each stream
(in non-decreasing log time) and returns the samples that became complete; memory holds only the
odometry since the oldest unfinished reading.

The rules (SPEC "extract", documented in docs/extract.md):

- each reading starts one sample; its path runs from the reading to the first contact after it or
  to the next reading of the same sensor, whichever comes first (the log's last reading of a
  sensor: to its last odometry); with one sensor that is the next reading, and the transducers of
  a ring, which fire together, each get the path until they fire again;
- odometry is interpolated at the reading and the path's end (position linearly, heading on the
  circle); a gap between odometry samples longer than ``max_gap_s``, or an implied speed above
  ``max_speed``, ends the path there, and a contact after such a break is not used;
- a reading with no odometry within ``max_gap_s`` on both sides is dropped (``no_odometry``);
- the path is expressed in the sensor frame at the reading (odometry pose ∘ sensor mount) and
  labelled by :func:`~sonarcal.labels.labelling.label_path`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core import se2
from ..core.grid import Grid
from ..core.records import Contacts, Odometry, Readings
from .labelling import Footprint, label_path

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass
class BuildCounts:
    """What the builder did with the readings it saw."""

    samples: int = 0
    hits: int = 0
    free_labels: int = 0
    hit_labels: int = 0
    no_odometry: int = 0
    paths_cut_by_gaps: int = 0


@dataclass(frozen=True)
class BuiltSamples:
    """Samples from one :meth:`SampleBuilder.feed`: (n,) times, ranges, sensor index (into the
    builder's mounts); (n, cells, cells) labels in that sensor's grid."""

    time_ns: IntArray
    range_m: FloatArray
    sensor: IntArray
    labels: NDArray[np.int8]


def _empty_readings() -> Readings:
    return Readings(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))


def _next_of_same_sensor(sensor: IntArray) -> IntArray:
    """(r,) index of the next reading of the same sensor, -1 where there is none yet."""
    out = np.full(sensor.shape[0], -1, dtype=np.int64)
    for s in np.unique(sensor).tolist():
        same = np.flatnonzero(sensor == s)
        out[same[:-1]] = same[1:]
    return out


@dataclass
class SampleBuilder:
    """Streaming segmentation of one log into samples (see the module docstring for the rules).

    Args:
        grid: the sensor grid.
        mounts: (s, 3) pose of each sensor in the body frame.
        footprint: ``center`` or ``body``.
        robot_radius: metres; places direction-only contacts on the perimeter, and ``body``.
        max_gap_s: longest odometry gap inside a path, seconds.
        max_speed: fastest plausible motion between odometry samples, m/s.
    """

    grid: Grid
    mounts: FloatArray
    footprint: Footprint = "center"
    robot_radius: float = 0.25
    max_gap_s: float = 1.0
    max_speed: float = 5.0
    counts: BuildCounts = field(default_factory=BuildCounts)
    _readings: Readings = field(default_factory=_empty_readings)
    _odom_t: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))
    _odom_pose: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    _contacts: list[tuple[int, FloatArray, float]] = field(default_factory=list)
    _contact_t: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))

    def feed(
        self, readings: Readings, odometry: Odometry, contacts: Contacts, *, final: bool = False
    ) -> BuiltSamples:
        """Add the next stretch of each stream; return the samples that are now complete.

        ``final`` says no more data follows: every pending reading is resolved.
        """
        self._append(readings, odometry, contacts)
        horizon = int(self._odom_t[-1]) if self._odom_t.size else None
        out_t: list[int] = []
        out_r: list[float] = []
        out_s: list[int] = []
        out_labels: list[NDArray[np.int8]] = []
        pending = self._readings
        following = _next_of_same_sensor(pending.sensor)
        done = 0
        for i in range(pending.time_ns.shape[0]):
            start = int(pending.time_ns[i])
            next_reading = int(pending.time_ns[following[i]]) if following[i] >= 0 else None
            contact_index = int(np.searchsorted(self._contact_t, start, side="right"))
            contact_t = (
                int(self._contact_t[contact_index])
                if contact_index < self._contact_t.size
                else None
            )
            ends = [t for t in (next_reading, contact_t) if t is not None]
            end = min(ends) if ends else None
            if not final and (end is None or horizon is None or horizon < end):
                break  # wait for the end event and the odometry that covers it
            done = i + 1
            if end is None:
                end = horizon if horizon is not None else start
            hit_index = contact_index if contact_t is not None and contact_t == end else None
            labels = self._label(start, end, int(pending.sensor[i]), hit_index)
            if labels is None:
                self.counts.no_odometry += 1
                continue
            out_t.append(start)
            out_r.append(float(pending.range_m[i]))
            out_s.append(int(pending.sensor[i]))
            out_labels.append(labels)
        self._readings = Readings(
            pending.time_ns[done:], pending.range_m[done:], pending.sensor[done:]
        )
        self._trim()
        cells = self.grid.cells
        return BuiltSamples(
            np.asarray(out_t, dtype=np.int64),
            np.asarray(out_r, dtype=np.float64),
            np.asarray(out_s, dtype=np.int64),
            np.stack(out_labels) if out_labels else np.zeros((0, cells, cells), np.int8),
        )

    def _append(self, readings: Readings, odometry: Odometry, contacts: Contacts) -> None:
        r = self._readings
        self._readings = Readings(
            np.concatenate([r.time_ns, readings.time_ns]),
            np.concatenate([r.range_m, readings.range_m]),
            np.concatenate([r.sensor, readings.sensor]),
        )
        finite = np.isfinite(odometry.pose).all(axis=1)
        self._odom_t = np.concatenate([self._odom_t, odometry.time_ns[finite]])
        self._odom_pose = np.concatenate([self._odom_pose, odometry.pose[finite]])
        for t, point, bearing in zip(
            contacts.time_ns.tolist(), contacts.point_body, contacts.bearing.tolist(), strict=True
        ):
            self._contacts.append((t, point, bearing))
        self._contact_t = np.asarray([c[0] for c in self._contacts], dtype=np.int64)

    def _trim(self) -> None:
        """Forget odometry and contacts older than the oldest pending reading (keep one before)."""
        if self._readings.time_ns.size:
            oldest = int(self._readings.time_ns[0])
        elif self._odom_t.size:
            oldest = int(self._odom_t[-1])
        else:
            return
        keep_from = max(int(np.searchsorted(self._odom_t, oldest, side="right")) - 1, 0)
        self._odom_t = self._odom_t[keep_from:]
        self._odom_pose = self._odom_pose[keep_from:]
        first_contact = int(np.searchsorted(self._contact_t, oldest, side="right"))
        self._contacts = self._contacts[first_contact:]
        self._contact_t = self._contact_t[first_contact:]

    def _label(
        self, start: int, end: int, sensor: int, hit_index: int | None
    ) -> NDArray[np.int8] | None:
        """Labels of the reading at ``start``, path ending at ``end`` (ns); None: no odometry."""
        t, poses = self._odom_t, self._odom_pose
        lo = int(np.searchsorted(t, start, side="right")) - 1  # last sample at or before start
        if lo < 0 or (start - t[lo]) / 1e9 > self.max_gap_s:
            return None
        hi = min(int(np.searchsorted(t, end, side="left")), t.size - 1)  # first at or after end
        times = t[lo : hi + 1]
        steps_dt = np.diff(times) / 1e9
        steps_len = np.hypot(*np.diff(poses[lo : hi + 1, :2], axis=0).T)
        # a step exactly at the speed limit is not a jump, however its length rounds
        broken = (steps_dt > self.max_gap_s) | (
            steps_len > self.max_speed * np.maximum(steps_dt, 1e-3) * (1 + 1e-9)
        )
        if broken.any():
            path_end = max(int(times[int(np.argmax(broken))]), start)
            hit_index = None
            self.counts.paths_cut_by_gaps += 1
        else:
            path_end = min(end, int(t[-1]))
            if end > t[-1]:
                hit_index = None  # the contact lies beyond the odometry we have
        query = [start, *[int(x) for x in times if start < x < path_end], path_end]
        body_path = se2.interpolate(t.astype(np.float64), poses, np.asarray(query, np.float64))
        sensor_pose = se2.compose(body_path[0], self.mounts[sensor])
        to_sensor = se2.invert(sensor_pose)
        path_sensor = se2.transform_points(to_sensor, body_path[:, :2])
        hit = None
        if hit_index is not None:
            hit = self._hit_point(hit_index, body_path[-1], body_path)
            hit = se2.transform_points(to_sensor, hit)
        labels = label_path(
            path_sensor, hit, self.grid, footprint=self.footprint, robot_radius=self.robot_radius
        )
        self.counts.samples += 1
        self.counts.hits += hit is not None and bool((labels == 1).any())
        self.counts.free_labels += int(np.count_nonzero(labels == 0))
        self.counts.hit_labels += int(np.count_nonzero(labels == 1))
        return labels

    def _hit_point(self, index: int, body_at_contact: FloatArray, path: FloatArray) -> FloatArray:
        """The contact point in the odometry frame."""
        _, point, bearing = self._contacts[index]
        if np.isfinite(point).all():
            local = point
        else:
            if not np.isfinite(bearing):
                motion = path[-1, :2] - path[max(path.shape[0] - 2, 0), :2]
                moving = np.hypot(*motion) > 1e-9
                world_bearing = np.arctan2(motion[1], motion[0]) if moving else body_at_contact[2]
                bearing = float(se2.wrap_angle(world_bearing - body_at_contact[2]))
            local = self.robot_radius * np.array([np.cos(bearing), np.sin(bearing)])
        return se2.transform_points(body_at_contact, local)
