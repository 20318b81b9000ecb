"""demo: wall seconds of ``sonarcal demo`` as a user runs it, against its 60 s target.

A fresh process runs the whole workflow into a temporary folder (the README's first command,
after installation). Quick mode runs a reduced demo (1,000 calibration and 200 test episodes).
The ratio is target over measured seconds: above 1 means within the target.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGET_S = 60.0


def run(quick: bool = False) -> dict[str, Any]:
    """Measure once (the demo is itself a minute of work); the ``demo`` entry of the JSON."""
    sizes = ["--episodes", "1000", "--test-episodes", "200"] if quick else []
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        child = subprocess.run(
            [
                sys.executable,
                "-m",
                "sonarcal",
                "demo",
                str(Path(folder) / "demo"),
                *sizes,
                "--json",
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        seconds = time.perf_counter() - start
    summary = json.loads(child.stdout)
    return {
        "seconds": seconds,
        "baseline": {"name": "the 60 s target", "seconds": TARGET_S},
        "ratio": TARGET_S / seconds,
        "input": {"quick": quick, "arguments": sizes or "defaults"},
        "stage_seconds": summary["stage_seconds"],
        "brier": {k: v["brier"] for k, v in summary["evaluation"]["models"].items()},
    }


if __name__ == "__main__":
    print(json.dumps(run(quick=False), indent=2))
