"""`data_samples/`: the commands in its README regenerate its files, on any machine.

Byte-for-byte sameness is promised and tested on one machine (each stage's determinism test). Across
machines numpy's SIMD paths for sin, cos and exp may differ in their last bits, so the regenerated
files are compared with the committed ones by what matters (docs/robustness.md, "Determinism"):

- logs and grids decode to the same topics and message counts, log times within ``TIME_TOL_NS``;
  where payloads differ (up to ``DECODED_PER_TOPIC`` messages a topic, evenly spread) every float
  field within ``FLOAT_TOL`` (absolute and relative); integer arrays (occupancy values) agreeing on
  at least ``AGREE`` of their elements;
- samples: the same ranges, stamps within ``TIME_TOL_NS``, labels agreeing on ``AGREE`` of cells;
- models: predictions within ``PREDICTION_TOL`` of each other at every cell and range;
- figures: at most ``PIXEL_SHARE`` of the pixels differ by more than ``PIXEL_TOL`` in a channel from
  every pixel within ``PIXEL_SHIFT`` of them (an edge may move by two pixels); drawn by another
  matplotlib version, the colour histograms agree within ``HISTOGRAM_TOL``.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shlex
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread
from mcap.reader import make_reader

from sonarcal import load_model
from sonarcal.logs.rosio.cdr.schemas import typestore_from_schema
from tests.conftest import REPO

SAMPLES = REPO / "data_samples"
FLOAT_TOL = 1e-6
TIME_TOL_NS = 1000  # log times come from float seconds: a last bit can move one by a nanosecond
AGREE = 0.999
PREDICTION_TOL = 0.02
PIXEL_TOL = 0.1
PIXEL_SHARE = 0.005
DECODED_PER_TOPIC = 500  # messages whose payloads differ, evenly spread, decoded and compared
PIXEL_SHIFT = 2
HISTOGRAM_TOL = 0.02  # measured 0.009 between matplotlib 3.8 and 3.11 drawing the same model


def _commands() -> list[list[str]]:
    readme = (SAMPLES / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", readme, flags=re.S)
    return [
        shlex.split(line)[1:]
        for block in blocks
        for line in block.replace("\\\n", " ").splitlines()
        if line.startswith("sonarcal ")
    ]


def _output(args: list[str]) -> str:
    return args[args.index("-o") + 1]


@dataclasses.dataclass
class Agreement:
    """Integer elements compared so far, and how many were equal."""

    compared: int = 0
    equal: int = 0

    def add(self, made: np.ndarray, expected: np.ndarray) -> None:
        assert made.shape == expected.shape
        self.compared += made.size
        self.equal += int(np.count_nonzero(made == expected))

    def check(self, what: str) -> None:
        share = self.equal / self.compared if self.compared else 1.0
        assert share >= AGREE, f"{what}: only {share:.5f} of {self.compared} integers agree"


def _leaves(value: Any) -> Iterator[Any]:
    """Every leaf of a decoded message, in field order."""
    fields = getattr(type(value), "__dataclass_fields__", None)
    if fields is not None:
        for name in fields:
            yield from _leaves(getattr(value, name))
    elif isinstance(value, list):
        for item in value:
            yield from _leaves(item)
    else:
        yield value


class Floats:
    """Float leaves of pairs of messages, compared at once."""

    def __init__(self) -> None:
        self.made: list[np.ndarray] = []
        self.expected: list[np.ndarray] = []

    def check(self, where: str) -> None:
        if self.made:
            np.testing.assert_allclose(
                np.concatenate(self.made),
                np.concatenate(self.expected),
                rtol=FLOAT_TOL,
                atol=FLOAT_TOL,
                err_msg=where,
            )


def _assert_close(
    made: Any, expected: Any, where: str, floats: Floats, integers: Agreement
) -> None:
    """Two decoded messages: floats collected, integer arrays counted, the rest equal."""
    for a, b in zip(_leaves(made), _leaves(expected), strict=True):
        if isinstance(a, float):
            floats.made.append(np.array([a]))
            floats.expected.append(np.array([b]))
            continue
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        if a_arr.dtype.kind == "f":
            floats.made.append(a_arr.ravel())
            floats.expected.append(b_arr.ravel())
        elif a_arr.dtype.kind in "iub" and a_arr.size > 1:
            integers.add(a_arr, b_arr)
        else:
            assert a == b, where


def _messages(path: Path) -> dict[str, list[tuple[int, bytes, Any]]]:
    """(log time, payload, schema) of every message, by topic, in log order."""
    out: dict[str, list[tuple[int, bytes, Any]]] = {}
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, message.data, schema))
    return out


def _decode(data: bytes, schema: Any) -> Any:
    store = typestore_from_schema(schema.name, schema.encoding, schema.data.decode())
    return store.deserialize_cdr(data, schema.name)


def _has_integer_arrays(message: Any) -> bool:
    return any(np.asarray(v).dtype.kind in "iub" and np.size(v) > 1 for v in _leaves(message))


def assert_same_messages(made: Path, expected: Path) -> None:
    """Two MCAP logs hold the same messages, floats within ``FLOAT_TOL``, integer arrays agreeing
    on ``AGREE`` of their elements. Payloads that are equal in bytes are decoded only where their
    integers count (topics with integer arrays, such as occupancy grids)."""
    got, want = _messages(made), _messages(expected)
    assert sorted(got) == sorted(want)
    integers = Agreement()
    for topic, messages in want.items():
        assert len(got[topic]) == len(messages), topic
        decode_all = _has_integer_arrays(_decode(messages[0][1], messages[0][2]))
        floats = Floats()
        pairs = list(zip(got[topic], messages, strict=True))
        times_made, times_want = (
            np.array([m[0] for m in side]) for side in zip(*pairs, strict=True)
        )
        assert np.abs(times_made - times_want).max() <= TIME_TOL_NS, f"{topic}: log times"
        differing = [i for i, (a, b) in enumerate(pairs) if decode_all or a[1] != b[1]]
        stride = max(len(differing) // DECODED_PER_TOPIC, 1)
        for i in differing[::stride]:
            (_, data_made, schema), (t_want, data_want, _) = pairs[i]
            where = f"{made.name} {topic} at {t_want} ns"
            made_msg, want_msg = _decode(data_made, schema), _decode(data_want, schema)
            _assert_close(made_msg, want_msg, where, floats, integers)
        floats.check(f"{made.name} {topic}")
    integers.check(made.name)


def _assert_same_meta(made: Any, expected: Any, where: str) -> None:
    if isinstance(expected, dict):
        assert sorted(made) == sorted(expected), where
        for key in expected.keys() - {"sha256"}:  # an input's bytes depend on its compressor
            _assert_same_meta(made[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list):
        assert len(made) == len(expected), where
        for i, (a, b) in enumerate(zip(made, expected, strict=True)):
            _assert_same_meta(a, b, f"{where}[{i}]")
    elif isinstance(expected, int | float) and not isinstance(expected, bool):
        # counts of labels follow the labels: the same share may differ
        assert made == pytest.approx(expected, rel=1 - AGREE, abs=FLOAT_TOL), where
    else:
        assert made == expected, where


def assert_same_samples(made: Path, expected: Path) -> None:
    """Two samples files: the same ranges and stamps, labels agreeing on ``AGREE`` of the cells."""
    with np.load(made) as got, np.load(expected) as want:
        assert sorted(got.files) == sorted(want.files)
        np.testing.assert_allclose(got["ranges"], want["ranges"], rtol=FLOAT_TOL)
        np.testing.assert_allclose(got["stamps"], want["stamps"], rtol=0, atol=TIME_TOL_NS * 1e-9)
        labels = Agreement()
        labels.add(got["labels"], want["labels"])
        labels.check(f"{made.name} labels")
        _assert_same_meta(json.loads(str(got["meta"])), json.loads(str(want["meta"])), "meta")


def assert_same_predictions(made: Path, expected: Path) -> None:
    """Two model files predict within ``PREDICTION_TOL`` at every cell, on ranges over the model's
    whole span and for no echo."""
    got, want = load_model(made), load_model(expected)
    ranges = np.append(np.linspace(0.0, 6.0, 61), np.inf)
    difference = np.abs(got.predict(ranges) - want.predict(ranges))
    assert difference.max() <= PREDICTION_TOL, (
        f"{made.name}: predictions differ by {difference.max()}"
    )


def _outside_neighbourhood(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(h, w) where a channel of ``image`` lies more than ``PIXEL_TOL`` outside the range of
    ``reference`` within ``PIXEL_SHIFT`` pixels: a difference that moving an edge cannot explain."""
    k = PIXEL_SHIFT
    padded = np.pad(reference, ((k, k), (k, k), (0, 0)), mode="edge")
    h, w = reference.shape[:2]
    side = range(2 * k + 1)
    shifted = np.stack([padded[i : i + h, j : j + w] for i in side for j in side])
    low, high = shifted.min(axis=0), shifted.max(axis=0)
    return ((image < low - PIXEL_TOL) | (image > high + PIXEL_TOL)).any(axis=-1)


def _made_by(path: Path) -> str | None:
    """The ``Software`` a PNG names (matplotlib writes its version there)."""
    from PIL import Image

    with Image.open(path) as image:
        return image.info.get("Software")


def _colour_histogram(image: np.ndarray) -> np.ndarray:
    """Share of pixels in each of 8 × 8 × 8 colour bins."""
    bins = np.clip((image[..., :3] * 8).astype(int), 0, 7)
    flat = bins[..., 0] * 64 + bins[..., 1] * 8 + bins[..., 2]
    return np.bincount(flat.ravel(), minlength=512) / flat.size


def assert_same_pixels(made: Path, expected: Path) -> None:
    """Two figures of the same size whose pixels differ in at most ``PIXEL_SHARE`` of places,
    allowing an edge to move by ``PIXEL_SHIFT`` pixels. Drawn by another matplotlib version (whose
    layout may move whole panels), the figures' colour histograms agree within ``HISTOGRAM_TOL``
    instead."""
    got, want = imread(made), imread(expected)
    assert got.shape == want.shape
    if _made_by(made) == _made_by(expected):
        differing = (_outside_neighbourhood(got, want) | _outside_neighbourhood(want, got)).mean()
        tolerance = PIXEL_SHARE
    else:
        differing = 0.5 * np.abs(_colour_histogram(got) - _colour_histogram(want)).sum()
        tolerance = HISTOGRAM_TOL
    assert differing <= tolerance, f"{made.name}: {differing:.4f} of the pixels differ"


COMPARE: dict[str, Callable[[Path, Path], None]] = {
    ".mcap": assert_same_messages,
    ".png": assert_same_pixels,
}


def _compare(made: Path, expected: Path) -> None:
    if made.suffix == ".npz":
        kind = json.loads(str(np.load(expected)["meta"])).get("kind")
        (assert_same_predictions if kind == "model" else assert_same_samples)(made, expected)
    else:
        COMPARE[made.suffix](made, expected)


def test_the_readme_lists_every_file_and_only_those() -> None:
    made = {Path(_output(args)).name for args in _commands()}
    present = {p.name for p in SAMPLES.iterdir() if p.name != "README.md"}
    assert made == present
    table = (SAMPLES / "README.md").read_text()
    assert all(f"`{name}`" in table for name in made)


def test_the_log_is_small() -> None:
    for path in SAMPLES.glob("*.mcap"):
        assert path.stat().st_size < 2_000_000, path


def _regenerate_and_compare(tmp_path: Path, invoke: Callable[..., Any]) -> set[str]:
    """Run the README's commands in ``tmp_path``, compare each output; the names whose bytes
    differ from the committed file's."""
    (tmp_path / "sonarcal").symlink_to(REPO / "sonarcal")  # package data, by the same path
    (tmp_path / "data_samples").mkdir()
    differ = set()
    for args in _commands():
        result = invoke(*args)
        assert result.exit_code == 0, (args, result.stdout, result.stderr)
        output = _output(args)
        _compare(tmp_path / output, REPO / output)
        if (tmp_path / output).read_bytes() != (REPO / output).read_bytes():
            differ.add(Path(output).name)
    return differ


def test_regenerating_gives_the_same_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, invoke: Callable[..., Any]
) -> None:
    monkeypatch.chdir(tmp_path)
    _regenerate_and_compare(tmp_path, invoke)


TRANSCENDENTALS = ("sin", "cos", "tan", "arcsin", "arccos", "arctan2", "exp", "expm1", "log")
TRANSCENDENTALS += ("log1p", "sqrt", "hypot")


def _off_by_an_ulp(function: Any, rng: np.random.Generator) -> Callable[..., Any]:
    """``function`` with each float result moved by -1, 0 or +1 ulp at random."""

    def noisy(*args: Any, **kwargs: Any) -> Any:
        out = function(*args, **kwargs)
        if np.ndim(out) == 0 and not isinstance(out, float | np.floating):
            return out
        result = np.asarray(out)
        if result.dtype.kind != "f":
            return out
        toward = np.choose(rng.integers(0, 3, result.shape), [-np.inf, np.nan, np.inf])
        moved = np.where(np.isnan(toward), result, np.nextafter(result, toward))
        return moved.astype(result.dtype) if result.ndim else result.dtype.type(moved)

    return noisy


def test_regenerating_on_a_cpu_that_rounds_otherwise_gives_the_same_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, invoke: Callable[..., Any]
) -> None:
    """Another CPU, emulated: every transcendental numpy function a random ulp off."""
    rng = np.random.default_rng(123)
    for name in TRANSCENDENTALS:
        monkeypatch.setattr(np, name, _off_by_an_ulp(getattr(np, name), rng))
    monkeypatch.chdir(tmp_path)
    differ = _regenerate_and_compare(tmp_path, invoke)
    assert {"calibration.mcap", "model.npz", "grids.mcap"} <= differ  # the noise reached them


def _with_one_range_moved(source: Path, target: Path, by_m: float) -> None:
    """A copy of the log ``source`` whose first Range reading is ``by_m`` metres longer."""
    from mcap.writer import Writer

    moved = False
    with source.open("rb") as stream, target.open("wb") as out:
        writer = Writer(out)
        writer.start()
        ids: dict[str, int] = {}
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            assert schema is not None
            if channel.topic not in ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.topic] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id
                )
            data = message.data
            if schema.name == "sensor_msgs/msg/Range" and not moved:
                store = typestore_from_schema(schema.name, schema.encoding, schema.data.decode())
                reading = store.deserialize_cdr(data, schema.name)
                if np.isfinite(reading.range):
                    reading.range += by_m
                    data = bytes(store.serialize_cdr(reading, schema.name))
                    moved = True
            writer.add_message(ids[channel.topic], message.log_time, data, message.publish_time)
        writer.finish()


def test_the_comparisons_see_a_flipped_label_a_moved_reading_and_a_changed_pixel(
    tmp_path: Path,
) -> None:
    """The tolerant comparisons are not blind: a real difference fails each of them."""
    expected = SAMPLES / "calibration.npz"
    with np.load(expected) as data:
        arrays = {name: data[name] for name in data.files}
    labels = arrays["labels"].copy()
    flat = labels.reshape(-1)
    flat[: int(flat.size * (1 - AGREE)) + 2] = 1  # a little more than the tolerated share
    np.savez(tmp_path / "flipped.npz", **{**arrays, "labels": labels})
    with pytest.raises(AssertionError, match="integers agree"):
        assert_same_samples(tmp_path / "flipped.npz", expected)

    log = SAMPLES / "test_drive.mcap"
    _with_one_range_moved(log, tmp_path / "same.mcap", 0.0)
    assert_same_messages(tmp_path / "same.mcap", log)
    _with_one_range_moved(log, tmp_path / "moved.mcap", 1e-4)
    with pytest.raises(AssertionError, match="/sonar/range"):
        assert_same_messages(tmp_path / "moved.mcap", log)

    picture = imread(SAMPLES / "fig4.png")
    changed = picture.copy()
    changed[: changed.shape[0] // 10] = 1.0 - changed[: changed.shape[0] // 10]
    from matplotlib.image import imsave

    for software in (_made_by(SAMPLES / "fig4.png"), "another matplotlib"):
        imsave(tmp_path / "changed.png", changed, metadata={"Software": software})
        with pytest.raises(AssertionError, match="pixels differ"):
            assert_same_pixels(tmp_path / "changed.png", SAMPLES / "fig4.png")
        imsave(tmp_path / "same.png", picture, metadata={"Software": software})
        assert_same_pixels(tmp_path / "same.png", SAMPLES / "fig4.png")
