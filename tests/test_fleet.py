"""A fleet's logs (issue 16): extract in parallel gives the serial bytes; failures per log."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sonarcal.core.progress import no_progress
from sonarcal.core.samples import file_sha256, load_samples
from sonarcal.errors import InputError
from sonarcal.labels.workers import (
    DaskRunner,
    LocalRunner,
    Probe,
    Recording,
    build,
    probe,
    recordings,
    require_build,
)
from tests.conftest import assert_clean_error, assert_same_bytes, run_sonarcal
from tests.test_extract import write_robot_bag


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Three small simulated recordings and a damaged copy of the first (cut mid-file)."""
    folder = tmp_path_factory.mktemp("fleet")
    logs = []
    for seed in (1, 2, 3):
        log = folder / f"robot{seed}.mcap"
        result = run_sonarcal("simulate", "-o", log, "--episodes", 60, "--seed", seed)
        assert result.returncode == 0, result.stderr
        logs.append(log)
    cut = folder / "cut.mcap"
    data = logs[0].read_bytes()
    cut.write_bytes(data[: len(data) // 3])
    return [*logs, cut]


def _extract(logs: list[Path], out: Path, *flags: str, cwd: Path | None = None) -> tuple[str, str]:
    result = run_sonarcal("extract", *logs, "-o", out, "--json", *flags, cwd=cwd)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary.pop("output") == str(out)
    return json.dumps(summary), result.stderr


def test_jobs_give_the_serial_bytes_summary_and_warnings(fleet: list[Path], tmp_path: Path) -> None:
    logs = [fleet[0], fleet[3], fleet[1], fleet[2]]
    serial = _extract(logs, tmp_path / "one.npz", "--jobs", "1")
    parallel = _extract(logs, tmp_path / "two.npz", "--jobs", "2")
    assert_same_bytes(tmp_path / "two.npz", tmp_path / "one.npz")
    assert parallel == serial
    assert serial[1].count("damaged input:") == 1  # the damage report, once, the same
    assert "cut.mcap: file ends at byte" in serial[1]
    summary = json.loads(serial[0])
    assert summary["failed"] == []
    assert summary["samples"] > 180


def test_an_unreadable_log_is_reported_and_the_rest_extracted(
    fleet: list[Path], tmp_path: Path
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log")
    logs = [fleet[1], bad, fleet[2]]
    summary, stderr = _extract(logs, tmp_path / "s.npz", "--jobs", "2")
    failed = json.loads(summary)["failed"]
    assert failed == [{"logs": str(bad), "error": failed[0]["error"]}]
    assert "not an MCAP file" in failed[0]["error"]
    assert f"warning: {bad} not extracted: " in stderr
    alone, _ = _extract([fleet[1], fleet[2]], tmp_path / "good.npz", "--jobs", "1")
    assert json.loads(summary)["samples"] == json.loads(alone)["samples"]
    strict = run_sonarcal("extract", *logs, "-o", tmp_path / "strict.npz", "--strict")
    assert "not an MCAP file" in assert_clean_error(strict)
    assert not (tmp_path / "strict.npz").exists()


def test_a_missing_log_is_reported_and_listed_without_a_hash(
    fleet: list[Path], tmp_path: Path
) -> None:
    missing, empty = tmp_path / "gone.mcap", tmp_path / "empty"
    empty.mkdir()
    summary, stderr = _extract([fleet[1], missing, empty], tmp_path / "s.npz", "--jobs", "1")
    failed = json.loads(summary)["failed"]
    assert failed[0] == {"logs": str(missing), "error": f"{missing} does not exist"}
    assert failed[1]["logs"] == str(empty)
    assert f"warning: {missing} not extracted: {missing} does not exist" in stderr
    sources = _model(tmp_path / "s.npz")[1]["sources"]
    assert sources[1] == {"path": str(missing), "sha256": None}
    assert sources[2] == {"path": str(empty), "sha256": None}  # a folder that lists no file
    assert sources[0]["path"] == str(fleet[1])
    assert sources[0]["sha256"] == hashlib.sha256(fleet[1].read_bytes()).hexdigest()
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log")
    every = run_sonarcal("extract", missing, bad, "-o", tmp_path / "none.npz")
    assert assert_clean_error(every) == f"error: {missing} does not exist"  # the first's reason


def test_a_log_without_static_transforms_continues_the_recording_before(tmp_path: Path) -> None:
    with_tf = write_robot_bag(tmp_path / "first")
    without = write_robot_bag(
        tmp_path / "second", edit=lambda messages, _t: [m for m in messages if m[0] != "/tf_static"]
    )
    other = tmp_path / "third"
    shutil.copytree(with_tf, other)
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log")
    inputs = [with_tf, without, other, bad, without]
    groups = recordings(inputs, [probe(path) for path in inputs])
    assert [list(g.paths) for g in groups] == [[with_tf, without], [other], [bad], [without]]
    assert groups[0].size == sum(p.stat().st_size for p in [*with_tf.iterdir(), *without.iterdir()])


def test_bad_jobs_and_unreachable_scheduler_are_clean_errors(
    fleet: list[Path], tmp_path: Path
) -> None:
    zero = run_sonarcal("extract", fleet[1], "-o", tmp_path / "s.npz", "--jobs", "0")
    assert zero.returncode == 2
    both = run_sonarcal(
        "extract", fleet[1], "-o", tmp_path / "s.npz", "--jobs", "2", "--scheduler", "tcp://x:1"
    )
    assert both.returncode == 2


def _model(path: Path) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    with np.load(path) as archive:
        arrays = {k: archive[k] for k in archive.files if k != "meta"}
        return arrays, json.loads(str(archive["meta"]))


def test_statistics_train_the_samples_model_and_merge_exactly(
    fleet: list[Path], tmp_path: Path
) -> None:
    log = fleet[1]
    _extract([log], tmp_path / "s.npz")
    summary, _ = _extract([log], tmp_path / "st.npz", "--stats")
    assert json.loads(summary)["samples"] == len(load_samples(tmp_path / "s.npz"))
    for source, model in (("s.npz", "m_samples.npz"), ("st.npz", "m_stats.npz")):
        trained = run_sonarcal("train", tmp_path / source, "-o", tmp_path / model)
        assert trained.returncode == 0, trained.stderr
    samples_arrays, samples_meta = _model(tmp_path / "m_samples.npz")
    stats_arrays, stats_meta = _model(tmp_path / "m_stats.npz")
    assert samples_arrays.keys() == stats_arrays.keys()
    for name, values in samples_arrays.items():
        np.testing.assert_array_equal(stats_arrays[name], values, err_msg=name)
    assert stats_meta["tuned_cone"] == samples_meta["tuned_cone"]
    assert stats_meta["samples_sha256"] == file_sha256(tmp_path / "st.npz")  # what it came from
    assert samples_meta["samples_sha256"] == file_sha256(tmp_path / "s.npz")
    assert stats_meta["network"] == samples_meta["network"]
    test_scores = stats_meta["scores"]["test"]["network"]  # type: ignore[index]
    expected = samples_meta["scores"]["test"]["network"]  # type: ignore[index]
    assert test_scores["brier"] == pytest.approx(expected["brier"], rel=1e-12)
    assert test_scores["ece"] == pytest.approx(expected["ece"], rel=1e-12)
    # two statistics files merge into the statistics of one run over both logs
    _extract([fleet[2]], tmp_path / "st2.npz", "--stats")
    _extract([log, fleet[2]], tmp_path / "both.npz", "--stats", "--jobs", "2")
    for inputs, model in (
        ([tmp_path / "st.npz", tmp_path / "st2.npz"], "merged.npz"),
        ([tmp_path / "both.npz"], "both_model.npz"),
        ([tmp_path / "s.npz", tmp_path / "st2.npz"], "mixed.npz"),
    ):
        trained = run_sonarcal("train", *inputs, "-o", tmp_path / model)
        assert trained.returncode == 0, trained.stderr
    merged, merged_meta = _model(tmp_path / "merged.npz")
    digests = "".join(f"{file_sha256(tmp_path / f)}\n" for f in ("st.npz", "st2.npz"))
    assert merged_meta["samples_sha256"] == hashlib.sha256(digests.encode()).hexdigest()
    for other in ("both_model.npz", "mixed.npz"):
        for name, values in _model(tmp_path / other)[0].items():
            np.testing.assert_array_equal(merged[name], values, err_msg=f"{other}: {name}")


def test_the_delta_rule_refuses_statistics(fleet: list[Path], tmp_path: Path) -> None:
    _extract([fleet[1]], tmp_path / "st.npz", "--stats")
    result = run_sonarcal(
        "train", tmp_path / "st.npz", "-o", tmp_path / "m.npz", "--optimizer", "delta"
    )
    assert "delta rule" in assert_clean_error(result)
    assert not (tmp_path / "m.npz").exists()


def test_statistics_files_are_deterministic(fleet: list[Path], tmp_path: Path) -> None:
    _extract([fleet[1], fleet[2]], tmp_path / "a.npz", "--stats", "--jobs", "1")
    _extract([fleet[1], fleet[2]], tmp_path / "b.npz", "--stats", "--jobs", "2")
    assert_same_bytes(tmp_path / "b.npz", tmp_path / "a.npz")
    assert _model(tmp_path / "a.npz")[1]["kind"] == "stats"


def test_a_dask_cluster_gives_the_serial_output(fleet: list[Path], tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log")
    logs = [fleet[1], bad, fleet[2], fleet[3]]
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        for flags, name in (((), "samples"), (("--stats",), "stats")):
            on_dask = _extract(
                logs,
                tmp_path / f"dask_{name}.npz",
                "--scheduler",
                cluster.scheduler_address,
                *flags,
            )
            serial = _extract(logs, tmp_path / f"one_{name}.npz", "--jobs", "1", *flags)
            assert on_dask == serial
            assert_same_bytes(tmp_path / f"dask_{name}.npz", tmp_path / f"one_{name}.npz")
        assert f"{bad} not extracted" in serial[1]
        # the workers, not the client, open the logs: paths relative to the workers' folder,
        # from a client in a folder where they name nothing, give the local run's output
        here = [Path(os.path.relpath(log)) for log in logs]
        elsewhere = tmp_path / "elsewhere"
        elsewhere.mkdir()
        address = cluster.scheduler_address
        remote = _extract(here, tmp_path / "remote.npz", "--scheduler", address, cwd=elsewhere)
        assert remote == _extract(here, tmp_path / "local.npz", "--jobs", "1")
        assert_same_bytes(tmp_path / "remote.npz", tmp_path / "local.npz")
        nowhere = run_sonarcal(  # a relative path the workers do not see: where it was looked for
            "extract", "no-such.mcap", "-o", tmp_path / "n.npz", "--scheduler", address
        )
        assert "relative paths are read in the Dask workers' own folder" in assert_clean_error(
            nowhere
        )
    gone = run_sonarcal(
        "extract", fleet[1], "-o", tmp_path / "x.npz", "--scheduler", "tcp://127.0.0.1:9"
    )
    assert "Dask scheduler" in assert_clean_error(gone)


def _dies_on_doomed(paths: list[Path], _progress: object) -> str:
    """A task whose process is killed (SIGKILL, as the out-of-memory killer does) on doomed.mcap."""
    if paths[0].name == "doomed.mcap":
        os.kill(os.getpid(), signal.SIGKILL)
    return paths[0].name


_FORKED_RUN = """
import json, sys
from pathlib import Path
from sonarcal.core.progress import no_progress
from sonarcal.labels.workers import LocalRunner, Recording
from tests.test_fleet import _dies_on_doomed
groups = [Recording((Path(p),)) for p in sys.argv[1:]]
with LocalRunner(jobs=2).started() as active:
    pool = active.pool is not None
    outcomes = active.run(_dies_on_doomed, groups, no_progress)
print(json.dumps([pool, [[o.value, o.error, [str(p) for p in o.paths]] for o in outcomes]]))
"""


def _killed_worker_run(groups: list[Recording], forked: bool) -> tuple[bool, list[Any]]:
    """(a pool was started beforehand, [value, error, paths] per recording). Forked at start:
    in a fresh process, single-threaded as the CLI is (this one may hold Dask's threads, and
    then ``started()`` rightly falls back to the fork server)."""
    if not forked:
        outcomes = LocalRunner(jobs=2).run(_dies_on_doomed, groups, no_progress)
        return False, [[o.value, o.error, [str(p) for p in o.paths]] for o in outcomes]
    child = subprocess.run(
        [sys.executable, "-c", _FORKED_RUN, *(str(g.paths[0]) for g in groups)],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    pool, outcomes = json.loads(child.stdout)
    return pool, outcomes


@pytest.mark.parametrize("forked", [False, True], ids=["fork-server", "forked-at-start"])
def test_a_killed_worker_process_fails_its_recording_only(tmp_path: Path, forked: bool) -> None:
    names = ["a.mcap", "doomed.mcap", "b.mcap", "c.mcap"]
    groups = [Recording((tmp_path / name,)) for name in names]
    pool, outcomes = _killed_worker_run(groups, forked)
    assert pool == forked
    assert [o[0] for o in outcomes] == ["a.mcap", None, "b.mcap", "c.mcap"]
    assert outcomes[1][1] == "its worker process died (killed or out of memory)"
    assert [o[2] for o in outcomes] == [[str(p) for p in g.paths] for g in groups]


def test_a_killed_dask_worker_fails_its_recording_only(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    dask = pytest.importorskip("dask")

    groups = [Recording((tmp_path / name,)) for name in ("a.mcap", "doomed.mcap", "b.mcap")]
    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 0}),
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster,
    ):
        outcomes = DaskRunner(cluster.scheduler_address).run(_dies_on_doomed, groups, no_progress)
    assert [o.value for o in outcomes] == ["a.mcap", None, "b.mcap"]
    assert outcomes[1].error == "its Dask worker died (killed or out of memory)"


def test_inputs_probed_by_another_build_are_refused(tmp_path: Path) -> None:
    """A Dask worker of another sonarcal build (the same version number, other code) returned
    results the client misread: a traceback (AttributeError) instead of a message."""
    assert probe(tmp_path / "none.mcap").build == build() != ""
    require_build([Probe(True, 1.0, build()), Probe(None, 0.0, build())])
    with pytest.raises(InputError, match=r"another build of sonarcal \(an older one\) than this"):
        require_build([Probe(True, 1.0, build()), Probe(True, 1.0)])
