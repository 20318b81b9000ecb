"""Ring geometries: ARIA's Pioneer table places echoes exactly; ring files are checked."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sonarcal.core.ring import load_ring, transducer_frame, transducer_of
from tests.conftest import assert_clean_error, run_sonarcal


def test_pioneer_places_a_synthetic_echo_exactly() -> None:
    ring = load_ring("pioneer3dx")
    assert len(ring) == 16
    ranges = np.full(16, 1.0)
    ranges[2] = 2.0
    points = ring.echo_points(ranges)
    # transducer 2: (148 mm, 78 mm) facing 30°; an echo 2 m out
    assert points[2] == pytest.approx([0.148 + 2 * math.sqrt(3) / 2, 0.078 + 2 * 0.5], abs=1e-12)
    assert points[12] == pytest.approx(  # (−255, 27) mm facing 170°
        [-0.255 + math.cos(math.radians(170)), 0.027 + math.sin(math.radians(170))], abs=1e-12
    )
    back = ring.ranges_from_points(points[None])
    np.testing.assert_allclose(back[0], ranges, atol=1e-12)
    far = ring.echo_points(np.full(16, 5.0)).astype(np.float32)  # ARIA's no echo, as float32
    assert np.isinf(ring.ranges_from_points(far[None].astype(np.float64))).all()
    assert (ring.field_of_view, ring.min_range, ring.max_range) == (math.radians(30), 0.1, 5.0)


def test_the_front_ring_keeps_transducers_0_to_7() -> None:
    full, front = load_ring("pioneer3dx"), load_ring("pioneer3dx-front")
    assert front.ids.tolist() == list(range(8))
    np.testing.assert_array_equal(front.poses, full.poses[:8])
    assert front.pose_of(8) is None
    assert full.pose_of(15) == pytest.approx([-0.157, 0.136, math.pi / 2])
    assert transducer_frame(3) == "sonar_3"
    assert transducer_of("sonar_3") == 3
    assert transducer_of("/robot/sonar12") == 12
    assert transducer_of("sonar") is None


def test_a_ring_file_gives_its_transducers(tmp_path: Path) -> None:
    path = tmp_path / "ring.toml"
    path.write_text(
        "field_of_view_deg = 20.0\nmin_range = 0.2\nmax_range = 4.0\nno_echo_range = 6.0\n"
        "transducers = [[0.1, 0.0, 0.0], [0.0, 0.1, 90]]\n"
        "[bumpers]\nfront_bumpers = [45, 0, -45]\n"
    )
    ring = load_ring(str(path))
    assert list(ring.bumpers) == ["front_bumpers"]
    np.testing.assert_allclose(ring.bumpers["front_bumpers"], np.radians([45, 0, -45]))
    assert load_ring("pioneer3dx").bumpers == {}  # ARIA gives no bearings: not guessed
    np.testing.assert_allclose(ring.poses, [[0.1, 0.0, 0.0], [0.0, 0.1, math.pi / 2]])
    assert (ring.min_range, ring.max_range, ring.no_echo_range) == (0.2, 4.0, 6.0)
    assert ring.field_of_view == pytest.approx(math.radians(20))


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("min_range = 0.1\n", "missing key field_of_view_deg"),
        ("colour = 1\n", "unknown key colour"),
        (
            "field_of_view_deg = 30\nmin_range = 1\nmax_range = 0.5\ntransducers = [[0,0,0]]\n",
            "min_range < max_range",
        ),
        (
            "field_of_view_deg = 30\nmin_range = 0\nmax_range = 5\ntransducers = [[0,0]]\n",
            "[x_m, y_m, heading_deg]",
        ),
        (
            "field_of_view_deg = 'wide'\nmin_range = 0\nmax_range = 5\ntransducers = [[0,0,0]]\n",
            "field_of_view_deg must be a finite number",
        ),
        ("transducers = [\n", "not valid TOML"),
        (
            "field_of_view_deg = 30\nmin_range = 0\nmax_range = 5\ntransducers = [[0,0,0]]\n"
            "[bumpers]\nside_bumpers = [90]\n",
            "unknown [bumpers] field side_bumpers",
        ),
        (
            "field_of_view_deg = 30\nmin_range = 0\nmax_range = 5\ntransducers = [[0,0,0]]\n"
            "[bumpers]\nfront_bumpers = []\n",
            "segment bearings in degrees",
        ),
    ],
)
def test_a_bad_ring_file_is_one_error_line(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = run_sonarcal(
        "extract", tmp_path / "none.mcap", "-o", tmp_path / "s.npz", "--ring", path
    )
    assert says in assert_clean_error(result)


def test_an_unknown_ring_name_lists_the_built_in_ones(tmp_path: Path) -> None:
    result = run_sonarcal(
        "extract", tmp_path / "none.mcap", "-o", tmp_path / "s.npz", "--ring", "pioneer2"
    )
    error = assert_clean_error(result)
    assert "pioneer3dx, pioneer3dx-front" in error
