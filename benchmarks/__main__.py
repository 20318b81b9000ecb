"""``python -m benchmarks [--quick] [--json PATH] [--only STAGE,...]``: every stage's benchmark.

Each stage runs in its own child process with one BLAS thread (the targets are for one core of a
2-core machine), so its peak RSS is its own. Every entry holds the measured rate with its unit,
the baseline measured in the same run, and their ratio; see docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sonarcal import __version__

STAGES = ("simulate", "extract", "train", "convert", "demo", "maps", "fleet")
ROOT = Path(__file__).resolve().parents[1]
_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_CHILD = """
import json, sys, importlib
from benchmarks._timing import peak_rss_mb
stage, quick = sys.argv[1], sys.argv[2] == "1"
result = importlib.import_module("benchmarks." + stage).run(quick)
result["peak_rss_mb"] = peak_rss_mb()
print("RESULT " + json.dumps(result))
"""


def run_stage(stage: str, quick: bool) -> dict[str, Any]:
    """One stage's entry, measured in a child process (its output is passed through)."""
    env = {**os.environ, **dict.fromkeys(_THREADS, "1")}
    child = subprocess.run(
        [sys.executable, "-c", _CHILD, stage, "1" if quick else "0"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    lines = child.stdout.splitlines()
    for line in lines:
        if not line.startswith("RESULT "):
            print(f"  {line}")
    if child.returncode != 0:
        return {"error": (child.stderr.strip().splitlines() or ["failed"])[-1]}
    return dict(json.loads(next(x for x in lines if x.startswith("RESULT "))[7:]))


def machine() -> dict[str, Any]:
    """Where the figures come from."""
    blas = np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas", {})
    return {
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "numpy": np.__version__,
        "numpy_blas": f"{blas.get('name', '?')} {blas.get('version', '')}".strip(),
    }


def _headline(stage: str, entry: dict[str, Any]) -> str:
    if "error" in entry:
        return f"{stage}: failed: {entry['error']}"
    rate = next(
        (f"{entry[k]:,.0f} {k.removesuffix('_per_s')}/s" for k in entry if k.endswith("_per_s")),
        f"{entry.get('seconds') or float('nan'):.3f} s",
    )
    ratio = entry.get("ratio")
    return (
        f"{stage}: {rate}, ratio {ratio:.3g} to {entry['baseline']['name']}"
        if ratio
        else f"{stage}: {rate}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="reduced sizes, under a minute in all")
    parser.add_argument("--json", type=Path, help="write the results to this file")
    parser.add_argument("--only", help="comma-separated stages (default: all)")
    args = parser.parse_args(argv)
    stages = args.only.split(",") if args.only else list(STAGES)
    unknown = sorted(set(stages) - set(STAGES))
    if unknown:
        parser.error(f"unknown stage(s) {', '.join(unknown)}; choose from {', '.join(STAGES)}")
    results: dict[str, Any] = {}
    for stage in stages:
        print(f"[{stage}]")
        results[stage] = run_stage(stage, args.quick)
        print(_headline(stage, results[stage]))
    results["machine"] = machine()
    results["sonarcal_version"] = __version__
    results["quick"] = args.quick
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    return 1 if any("error" in results[s] for s in stages) else 0


if __name__ == "__main__":
    raise SystemExit(main())
