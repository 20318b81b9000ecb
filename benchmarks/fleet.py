"""Fleet stage (issue 16): extract over 8 logs serially, on 2 worker processes, on a 2-worker Dask
``LocalCluster``; peak memory of ``extract --stats`` over 8 logs against one log; ``train`` from
the statistics of 10 million samples against ``train`` from the 8 logs' own.

Beside them, an uncoordinated reference (``split2``): the same 8 logs as two independent
``--jobs 1`` processes, each given half the bytes, started together — what this machine gives two
processes of this work at that moment, with none of sonarcal's coordination (and none of its
dynamic assignment, which can beat a fixed split): ``speedup_split2`` near ``speedup_jobs2`` says
the machine, not the pool, sets the figure."""

from __future__ import annotations

import compileall
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

LOGS = 8
_MEASURED = """
import time
start = time.perf_counter()
import json, sys
from benchmarks._timing import peak_rss_mb
from sonarcal.cli import main
sys.argv[0] = "sonarcal"
try:
    main()
except SystemExit as done:
    assert not done.code, done.code
seconds = time.perf_counter() - start
print("MEASURED " + json.dumps({"seconds": seconds, "peak_rss_mb": peak_rss_mb()}))
"""


def _sonarcal(*args: str | Path) -> float:
    """Seconds of one ``python -m sonarcal`` run (it must succeed)."""
    return _together([args])


def _together(commands: list[tuple[str | Path, ...]]) -> float:
    """Seconds until every one of ``commands`` (``python -m sonarcal`` arguments), started at
    once, has finished (each must succeed)."""
    with tempfile.TemporaryFile() as first_err, tempfile.TemporaryFile() as second_err:
        errors = [first_err, second_err][: len(commands)]
        start = time.perf_counter()
        children = [
            subprocess.Popen(
                [sys.executable, "-m", "sonarcal", *map(str, args)],
                stdout=subprocess.DEVNULL,
                stderr=err,
            )
            for args, err in zip(commands, errors, strict=True)
        ]
        codes = [child.wait() for child in children]
        seconds = time.perf_counter() - start
        for code, args, err in zip(codes, commands, errors, strict=True):
            if code:
                err.seek(0)
                raise subprocess.CalledProcessError(code, args, stderr=err.read())
    return seconds


def _halves_by_bytes(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """The logs in two groups of (nearly) equal bytes: each log, largest first, to the lighter."""
    groups: tuple[list[Path], list[Path]] = ([], [])
    sizes = [0, 0]
    for size, path in sorted(((p.stat().st_size, p) for p in paths), reverse=True):
        lighter = int(sizes[1] < sizes[0])
        groups[lighter].append(path)
        sizes[lighter] += size
    return groups


_FLEET_STATS = """
import sys
from pathlib import Path
from benchmarks.fleet import fleet_stats
fleet_stats(Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]))
"""


def _measured(*args: str | Path) -> dict[str, float]:
    """Seconds (from the interpreter's start, imports included) and peak RSS (MiB) of one
    command (it must succeed) in a fresh process."""
    child = subprocess.run(
        [sys.executable, "-c", _MEASURED, *map(str, args)],
        check=True,
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    line = next(x for x in child.stdout.splitlines() if x.startswith("MEASURED "))
    return dict(json.loads(line.removeprefix("MEASURED ")))


def _median_trains(repeats: int, *commands: tuple[str | Path, ...]) -> list[dict[str, float]]:
    """Per command: the median seconds and the largest peak RSS of ``repeats`` runs, the
    commands run in turn."""
    runs: list[list[dict[str, float]]] = [[] for _ in commands]
    for _ in range(repeats):
        for done, args in zip(runs, commands, strict=True):
            done.append(_measured(*args))
    return [
        {
            "seconds": statistics.median(r["seconds"] for r in done),
            "peak_rss_mb": max(r["peak_rss_mb"] for r in done),
        }
        for done in runs
    ]


def fleet_stats(samples_path: Path, out: Path, total: int) -> None:
    """Statistics of ``total`` samples: ``LOGS`` recordings, each drawn with replacement from the
    extracted samples (so the readings are the logs' own), stamped one per 2 s after the other."""
    from sonarcal.core.samples import Samples, load_samples  # noqa: PLC0415
    from sonarcal.core.trainstats import TrainingStats, merge_stats, save_stats  # noqa: PLC0415

    pool = load_samples(samples_path)
    draw = np.random.default_rng(16)
    per_recording = total // LOGS
    parts = []
    for recording in range(LOGS):
        pick = draw.integers(0, pool.ranges.shape[0], per_recording)
        stamps = recording * 4.0 * per_recording + 2.0 * np.arange(per_recording, dtype=np.float64)
        resampled = Samples(pool.ranges[pick], pool.labels[pick], stamps, pool.grid, pool.sensor)
        parts.append(TrainingStats.from_samples(resampled))
    save_stats(out, merge_stats(parts), meta={}, force=True)


def run(quick: bool) -> dict[str, Any]:
    """``speedup_jobs2``, ``speedup_dask2`` (median seconds of ``--jobs 1`` over theirs), the
    memory of ``--stats`` and ``train_from_stats``."""
    from distributed import LocalCluster  # noqa: PLC0415  (the optional extra)

    episodes = "150" if quick else "1000"
    samples = 1_000_000 if quick else 10_000_000
    repeats = 1 if quick else 5
    # every measured process loads compiled bytecode, as an installed package does (where
    # PYTHONDONTWRITEBYTECODE is set, a source tree is otherwise compiled again by each process)
    import sonarcal  # noqa: PLC0415

    compileall.compile_dir(Path(sonarcal.__file__).parent, quiet=1)
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        logs = [work / f"robot{i}.mcap" for i in range(LOGS)]
        for i, log in enumerate(logs):
            _sonarcal("simulate", "-o", log, "--episodes", episodes, "--seed", str(i))
        out, own_stats, drawn_stats = work / "out.npz", work / "own.npz", work / "fleet.npz"
        one_log = _measured("extract", logs[0], "-o", work / "one.npz", "--stats", "--jobs", "1")
        serial = _measured("extract", *logs, "-o", own_stats, "--stats", "--jobs", "1")
        _sonarcal("extract", *logs, "-o", out, "--jobs", "1")
        subprocess.run(  # in a process of its own: its gigabytes would slow what follows
            [sys.executable, "-c", _FLEET_STATS, str(out), str(drawn_stats), str(samples)],
            check=True,
            cwd=Path(__file__).resolve().parents[1],
        )
        own, fleet = _median_trains(
            repeats,
            ("train", own_stats, "-o", work / "own-model.npz", "--force"),
            ("train", drawn_stats, "-o", work / "fleet-model.npz", "--force"),
        )
        extract: tuple[str | Path, ...] = ("extract", *logs, "-o", out, "--force")
        halves: list[tuple[str | Path, ...]] = [
            ("extract", *part, "-o", work / f"half{i}.npz", "--force", "--jobs", "1")
            for i, part in enumerate(_halves_by_bytes(logs))
        ]
        times: dict[str, list[float]] = {"jobs1": [], "jobs2": [], "split2": [], "dask2": []}
        for _ in range(repeats):  # interleaved, so a slow spell of the machine hits all
            times["jobs1"].append(_sonarcal(*extract, "--jobs", "1"))
            times["jobs2"].append(_sonarcal(*extract, "--jobs", "2"))
            times["split2"].append(_together(halves))
        with LocalCluster(  # started after: its idle processes would slow the local runs
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster:
            for _ in range(repeats):
                times["dask2"].append(_sonarcal(*extract, "--scheduler", cluster.scheduler_address))
    median = {name: statistics.median(t) for name, t in times.items()}
    return {
        "logs": LOGS,
        "episodes_per_log": int(episodes),
        "seconds": median["jobs2"],
        "repeats": repeats,
        "runs_s": times,
        "timings_s": {
            **median,
            "stats_one_log": one_log["seconds"],
            "stats_jobs1": serial["seconds"],
        },
        "speedup_jobs2": median["jobs1"] / median["jobs2"],
        "speedup_dask2": median["jobs1"] / median["dask2"],
        "speedup_split2": median["jobs1"] / median["split2"],
        "memory": {
            "stats_peak_rss_mb_one_log": one_log["peak_rss_mb"],
            "stats_peak_rss_mb_all_logs": serial["peak_rss_mb"],
            "ratio": serial["peak_rss_mb"] / one_log["peak_rss_mb"],
        },
        "train_from_stats": {
            "samples": samples,
            "seconds": fleet["seconds"],
            "peak_rss_mb": fleet["peak_rss_mb"],
            "baseline": {"name": f"train from the {LOGS} logs' own statistics", **own},
            "time_ratio": fleet["seconds"] / own["seconds"],
            "memory_ratio": fleet["peak_rss_mb"] / own["peak_rss_mb"],
        },
    }
