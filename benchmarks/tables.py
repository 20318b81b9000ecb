"""Docs tables rendered from a benchmark's JSON, so that the docs cannot disagree with a run.

``python -m benchmarks.tables`` rewrites the tables of docs/performance.md between their markers
``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` from the JSON files in ``benchmarks/results/``
(written by ``python -m benchmarks --only maps --json benchmarks/results/maps.json``);
``tests/test_docs.py`` checks that the committed tables are what the committed JSON renders.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
PERFORMANCE = HERE.parent / "docs" / "performance.md"
LEARNED = ("network-plain", "network", "network-beam", "tuned-cone")
BASELINES = ("gaussian", "cone", "range-sensor-layer", "map-tuned-cone")


def _pair(auc: float, brier: float) -> str:
    return f"{auc:.3f} / {brier:.3f}"


def maps_table(result: dict[str, Any]) -> str:
    """Median AUC / Brier per world, odometry and model, the overall medians and exact AUC."""
    maps = result["maps"]
    known = [n for n in (*LEARNED, *BASELINES) if n in maps["median_auc"]]
    names = known + sorted(set(maps["median_auc"]) - set(known))
    lines = [
        "| world / odometry | " + " | ".join(f"`{n}`" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, values in sorted(maps["per_world"].items()):
        cells = [_pair(values["auc"][n], values["brier"][n]) for n in names]
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    overall = [_pair(maps["median_auc"][n], maps["median_brier"][n]) for n in names]
    lines.append(f"| **median, all {len(maps['runs'])} runs** | " + " | ".join(overall) + " |")
    exact = [f"{maps['median_auc_exact_odometry'][n]:.3f}" for n in names]
    lines.append("| median AUC, exact odometry | " + " | ".join(exact) + " |")
    return "\n".join(lines)


def wins_table(result: dict[str, Any]) -> str:
    """The share of runs where each learned model beats every baseline, AUC and Brier."""
    wins = result["maps"]["wins_by_learned_model"]
    lines = ["| learned model | AUC | Brier |", "|---|---|---|"]
    for name in LEARNED:
        if name in wins:
            lines.append(f"| `{name}` | {wins[name]['auc']:.0%} | {wins[name]['brier']:.0%} |")
    return "\n".join(lines)


TABLES: dict[str, tuple[str, Callable[[dict[str, Any]], str]]] = {
    "maps-table": ("maps.json", maps_table),
    "maps-wins": ("maps.json", wins_table),
}


def render(text: str) -> str:
    """``text`` with every marked table rendered from its JSON."""
    for name, (source, table) in TABLES.items():
        result = json.loads((RESULTS / source).read_text(encoding="utf-8"))
        pattern = re.compile(rf"(<!-- {name}:begin -->\n)(?:.*?\n)?(<!-- {name}:end -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"docs/performance.md lacks the markers of {name}")
        rendered = table(result).replace("\\", "\\\\")  # literal in the replacement
        text = pattern.sub(rf"\g<1>{rendered}\n\g<2>", text)
    return text


def main() -> None:
    PERFORMANCE.write_text(render(PERFORMANCE.read_text(encoding="utf-8")), encoding="utf-8")


if __name__ == "__main__":
    main()
