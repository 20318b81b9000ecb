"""Segmentation of readings, odometry and contacts into samples, checked cell by cell."""

from __future__ import annotations

import numpy as np
import pytest

from sonarcal.core.grid import Grid
from sonarcal.core.records import Contacts, Odometry, Readings
from sonarcal.labels.segmentation import SampleBuilder

GRID = Grid(16, 0.25)
S = 10**9


def _readings(times_s: list[float], ranges: list[float]) -> Readings:
    return Readings(
        (np.asarray(times_s) * S).astype(np.int64),
        np.asarray(ranges, float),
        np.zeros(len(times_s), np.int64),
    )


def _odometry(times_s: np.ndarray, poses: np.ndarray) -> Odometry:
    return Odometry((np.asarray(times_s) * S).astype(np.int64), np.asarray(poses, float))


def _contacts(
    times_s: list[float], points: list[tuple[float, float]], bearings: list[float] | None = None
) -> Contacts:
    return Contacts(
        (np.asarray(times_s, float) * S).astype(np.int64),
        np.asarray(points, float).reshape(-1, 2),
        np.full(len(times_s), np.nan) if bearings is None else np.asarray(bearings, float),
    )


def _straight(
    t0: float, t1: float, x0: float, x1: float, *, n: int = 11, y: float = 0.1
) -> Odometry:
    t = np.linspace(t0, t1, n)
    x = np.linspace(x0, x1, n)
    return _odometry(t, np.column_stack([x, np.full(n, y), np.zeros(n)]))


def _builder(mount: tuple[float, float, float] = (0.0, 0.0, 0.0), **kw: object) -> SampleBuilder:
    return SampleBuilder(GRID, np.array([mount]), **kw)  # type: ignore[arg-type]


def _cells(labels: np.ndarray, value: int) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in np.argwhere(labels == value)}


def test_reading_drive_and_bump_give_free_cells_and_the_hit_cell() -> None:
    builder = _builder()
    out = builder.feed(
        _readings([0.0], [1.3]),
        _straight(0.0, 2.0, 0.0, 0.95),
        _contacts([2.0], [(0.25, 0.0)]),
        final=True,
    )
    assert out.labels.shape == (1, 16, 16)
    assert out.range_m.tolist() == [1.3]
    # the sensor grid is centred on the robot at the reading (y = 0.1 in odom): path along y = 0
    assert _cells(out.labels[0], 0) == {(8, 8), (8, 9), (8, 10), (8, 11)}
    assert _cells(out.labels[0], 1) == {(8, 12)}  # 0.95 + 0.25 = 1.2 m ahead
    assert builder.counts.samples == 1
    assert builder.counts.hits == 1


def test_labels_are_in_the_frame_of_an_offset_rotated_sensor() -> None:
    # sonar 0.2 m ahead of the centre, looking left: the forward drive runs along the sensor's -y
    builder = _builder(mount=(0.2, 0.0, np.pi / 2))
    out = builder.feed(
        _readings([0.0], [1.0]),
        _straight(0.0, 1.0, 0.0, 0.7, y=0.0),
        _contacts([1.0], [(0.25, 0.0)]),
        final=True,
    )
    free = _cells(out.labels[0], 0)
    hit = _cells(out.labels[0], 1)
    # body x ↦ sensor -y; centre at body x = 0 is sensor y = +0.2 (row 8), body x = 0.7 is y = -0.5
    assert free == {(r, 8) for r in (6, 7, 8)}
    assert hit == {(5, 8)}  # contact at body x = 0.95 → sensor y = -0.75 (row 5)


def test_the_next_reading_ends_the_path_before_a_later_contact() -> None:
    builder = _builder()
    odom = _straight(0.0, 2.0, 0.0, 1.9, n=21)
    out = builder.feed(
        _readings([0.0, 1.0], [1.0, 2.0]), odom, _contacts([2.0], [(0.25, 0.0)]), final=True
    )
    assert out.time_ns.tolist() == [0, S]
    assert _cells(out.labels[0], 1) == set()  # the first path stops at the second reading
    assert max(c for _, c in _cells(out.labels[0], 0)) == 11  # x up to 0.95 m
    assert _cells(out.labels[1], 1) == {(8, 12)}  # second reading at x = 0.95: hit at 1.9 + 0.25


def test_feeding_in_pieces_equals_feeding_at_once() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0, 20.0, 0.1)
    poses = np.column_stack(
        [
            np.cumsum(rng.uniform(0, 0.03, t.size)),
            np.cumsum(rng.uniform(-0.02, 0.02, t.size)),
            np.cumsum(rng.uniform(-0.05, 0.05, t.size)),
        ]
    )
    readings = _readings([0.0, 3.05, 7.0, 11.2, 15.0], [1.0, 2.0, np.inf, 0.5, 1.5])
    contacts = _contacts([2.5, 9.0, 14.0], [(0.25, 0.0), (0.0, 0.25), (0.2, 0.15)])
    whole = _builder().feed(readings, _odometry(t, poses), contacts, final=True)
    builder = _builder()
    parts = []
    for lo, hi in ((0, 4), (4, 10), (10, 16), (16, 20.01)):
        sel_o = (t >= lo) & (t < hi)
        sel_r = (readings.time_ns >= lo * S) & (readings.time_ns < hi * S)
        sel_c = (contacts.time_ns >= lo * S) & (contacts.time_ns < hi * S)
        parts.append(
            builder.feed(
                Readings(readings.time_ns[sel_r], readings.range_m[sel_r], readings.sensor[sel_r]),
                _odometry(t[sel_o], poses[sel_o]),
                Contacts(
                    contacts.time_ns[sel_c], contacts.point_body[sel_c], contacts.bearing[sel_c]
                ),
                final=hi > 20,
            )
        )
    np.testing.assert_array_equal(np.concatenate([p.time_ns for p in parts]), whole.time_ns)
    np.testing.assert_array_equal(np.concatenate([p.labels for p in parts]), whole.labels)
    assert whole.labels.shape[0] == 5
    assert builder._odom_t.size < t.size  # old odometry was forgotten on the way


def test_an_odometry_gap_ends_the_path_and_drops_the_contact() -> None:
    builder = _builder(max_gap_s=0.5)
    odom = _odometry(
        np.array([0.0, 0.2, 0.4, 2.0]), np.array([[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0], [1.0, 0, 0]])
    )
    out = builder.feed(_readings([0.0], [1.0]), odom, _contacts([2.0], [(0.25, 0.0)]), final=True)
    assert _cells(out.labels[0], 1) == set()
    assert _cells(out.labels[0], 0) == {(8, 8), (8, 9)}
    assert builder.counts.paths_cut_by_gaps == 1


def test_a_jump_in_odometry_ends_the_path() -> None:
    builder = _builder(max_speed=2.0)
    odom = _odometry(np.array([0.0, 0.1, 0.2]), np.array([[0, 0, 0], [0.1, 0, 0], [1.5, 0, 0]]))
    out = builder.feed(_readings([0.0], [1.0]), odom, _contacts([0.2], [(0.25, 0.0)]), final=True)
    assert _cells(out.labels[0], 0) == {(8, 8)}
    assert _cells(out.labels[0], 1) == set()


def test_a_reading_without_odometry_is_dropped_and_counted() -> None:
    builder = _builder()
    out = builder.feed(
        _readings([0.0, 10.0], [1.0, 1.0]),
        _straight(9.0, 12.0, 0, 1),
        _contacts([], []),
        final=True,
    )
    assert out.time_ns.tolist() == [10 * S]
    assert builder.counts.no_odometry == 1


@pytest.mark.parametrize(("bearing", "cell"), [(np.nan, (8, 12)), (np.pi / 2, (9, 11))])
def test_contacts_without_a_point_go_on_the_perimeter(
    bearing: float, cell: tuple[int, int]
) -> None:
    # no point: the bearing, or else the direction of motion (forward here), at robot_radius
    builder = _builder(robot_radius=0.3)
    out = builder.feed(
        _readings([0.0], [1.0]),
        _straight(0.0, 1.0, 0.0, 0.9, y=0.1),
        _contacts([1.0], [(np.nan, np.nan)], [bearing]),
        final=True,
    )
    assert _cells(out.labels[0], 1) == {cell}


def test_a_reading_waits_until_its_end_is_known() -> None:
    builder = _builder()
    first = builder.feed(_readings([0.0], [1.0]), _straight(0.0, 1.0, 0.0, 0.5), _contacts([], []))
    assert first.time_ns.size == 0  # no end event yet
    second = builder.feed(
        _readings([], []), _straight(1.1, 2.0, 0.55, 0.9), _contacts([1.5], [(0.25, 0.0)])
    )
    assert second.time_ns.tolist() == [0]
