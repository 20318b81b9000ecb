"""Docs tables rendered from the benchmarks' JSON, so that the docs cannot disagree with a run.

``python -m benchmarks.tables`` rewrites every table of :data:`TABLES` between its markers
``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in its doc, from the JSON files in
``benchmarks/results/``, written by

- ``python -m benchmarks --only simulate,extract,train,convert,demo --json
  benchmarks/results/stages.json``,
- ``python -m benchmarks --only maps --json benchmarks/results/maps.json``,
- ``python -m benchmarks --only fleet --json benchmarks/results/fleet.json``;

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
DOCS = HERE.parent / "docs"
LEARNED = ("network-plain", "network", "network-beam", "tuned-cone")
RING_LEARNED = ("ring-network", "ring-network-tempered", "ring-per-sensor", "ring-tuned-cone")
BASELINES = ("gaussian", "cone", "range-sensor-layer", "map-tuned-cone")


def _pair(auc: float, brier: float) -> str:
    return f"{auc:.3f} / {brier:.3f}"


def _maps_table(maps: dict[str, Any], learned: tuple[str, ...]) -> str:
    """Median AUC / Brier per world, odometry and model, the overall medians and exact AUC."""
    known = [n for n in (*learned, *BASELINES) if n in maps["median_auc"]]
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


WINS_HEADER = ("| share of runs | AUC | Brier |", "|---|---|---|")


def _wins_rows(maps: dict[str, Any], learned: tuple[str, ...]) -> list[str]:
    wins = maps["wins_by_learned_model"]
    return [
        f"| `{n}` beats every baseline | {wins[n]['auc']:.0%} | {wins[n]['brier']:.0%} |"
        for n in learned
        if n in wins
    ]


def maps_table(result: dict[str, Any]) -> str:
    """The single sonar's runs: :func:`_maps_table`."""
    return _maps_table(result["maps"], LEARNED)


def wins_table(result: dict[str, Any]) -> str:
    """The share of runs where each learned model beats every baseline, AUC and Brier."""
    return "\n".join([*WINS_HEADER, *_wins_rows(result["maps"], LEARNED)])


def ring_table(result: dict[str, Any]) -> str:
    """The ring's runs: :func:`_maps_table`, with the single sonar's ``network-beam`` beside."""
    ring = result["maps"]["ring"]
    return _maps_table(ring, RING_LEARNED)


def ring_wins_table(result: dict[str, Any]) -> str:
    """The ring's wins: over every baseline, over the single sonar, per transducer over pooled."""
    ring = result["maps"]["ring"]
    single, per = ring["ring_beats_single"], ring["per_sensor_beats_pooled"]
    median = ring["median_single"]
    versus = (
        f"`ring-network` beats the single sonar's `network-beam` (median "
        f"{_pair(median['auc'], median['brier'])})"
    )
    rows = [
        *_wins_rows(ring, RING_LEARNED),
        f"| {versus} | {single['auc']:.0%} | {single['brier']:.0%} |",
        f"| `ring-per-sensor` beats `ring-network` | {per['auc']:.0%} | {per['brier']:.0%} |",
    ]
    return "\n".join([*WINS_HEADER, *rows])


STAGE_TARGETS = {
    "simulate": "≥ 200 episodes/s, ratio ≥ 0.5",
    "extract": "ratio ≥ 2 (issue 14)",
    "train": "≤ 1 s, ≥ 20× to the same loss",
    "convert": "≥ 5 000 readings/s, ratio ≥ 2 (issue 14)",
    "demo": "≤ 60 s",
}


def _rate(entry: dict[str, Any], unit: str | None = None) -> str:
    """An entry's ``UNIT_per_s`` figure (default: its shortest-named, the headline) with its unit,
    else its seconds."""
    rates = sorted(
        (k for k, v in entry.items() if k.endswith("_per_s") and isinstance(v, int | float)),
        key=lambda k: (len(k), k),
    )
    if not rates:
        return f"{entry['seconds']:.3g} s"
    key = f"{unit}_per_s" if f"{unit}_per_s" in rates else rates[0]
    return f"{entry[key]:,.0f} {key.removesuffix('_per_s').replace('_', ' ')}/s"


def _unit(entry: dict[str, Any]) -> str | None:
    """The unit of an entry's first rate (``messages`` of ``messages_per_s``)."""
    return next((k.removesuffix("_per_s") for k in entry if k.endswith("_per_s")), None)


def _measured(stage: str, entry: dict[str, Any]) -> str:
    """A stage's headline figure, also in its baseline's unit when that differs; train's: the
    time to the loss every optimiser reaches."""
    if stage == "train":
        fast = entry["fast"]
        return (
            f"`fast` to a loss every optimiser reaches: {fast['seconds_to_target']:.3g} s "
            f"({fast['seconds_total']:.3g} s in all, {entry['n_samples']:,} samples)"
        )
    headline, like_baseline = _rate(entry), _rate(entry, _unit(entry["baseline"]))
    return headline if like_baseline == headline else f"{headline} ({like_baseline})"


def stages_table(result: dict[str, Any]) -> str:
    """One row per stage: the measured rate, the same run's baseline, their ratio, peak RSS."""
    lines = [
        "| stage | measured | baseline (same run) | ratio | target | peak RSS |",
        "|---|---|---|---|---|---|",
    ]
    for stage, target in STAGE_TARGETS.items():
        entry = result[stage]
        baseline = entry["baseline"]
        lines.append(
            f"| {stage} | {_measured(stage, entry)} | {baseline['name']}: {_rate(baseline)} | "
            f"{entry['ratio']:.3g} | {target} | {entry['peak_rss_mb']:.0f} MB |"
        )
    return "\n".join(lines)


_OPTIMISERS = {
    "fast": "`fast`",
    "delta_default": "delta rule, the default γ",
    "delta_tuned": "delta rule, γ tuned",
    "minibatch_tuned": "mini-batch delta rule (numpy), γ tuned",
}


def train_table(result: dict[str, Any]) -> str:
    """Each optimiser's time to the common loss and its held-out scores; the two references."""
    train = result["train"]
    lines = [
        "| optimiser | γ (quality / soonest) | total fit | to the common validation loss "
        "| test Brier | MSE to the true P |",
        "|---|---|---|---|---|---|",
    ]
    for name, label in _OPTIMISERS.items():
        fit, test = train[name], train["test"][name]
        kind = name.removesuffix("_tuned")
        gamma = (
            f"{train['gamma_chosen'][kind]} / {fit['gamma_soonest_to_target']}"
            if name.endswith("_tuned")
            else (str(train["gamma_default"]) if name == "delta_default" else "—")
        )
        soon = fit["seconds_to_target"]
        lines.append(
            f"| {label} | {gamma} | {fit['seconds_total']:.3g} s | "
            f"{'never' if soon is None else f'{soon:.3g} s'} | {test['brier']:.6f} | "
            f"{test['mse_to_truth']:.6f} |"
        )
    for name, label in (
        ("least_squares_at_fast_fit", "exact ridge least squares at `fast`'s widths"),
        ("true_model", "the true model (the floor)"),
    ):
        test = train["test"][name]
        lines.append(f"| {label} | | | | {test['brier']:.6f} | {test['mse_to_truth']:.6f} |")
    return "\n".join(lines)


def fleet_table(result: dict[str, Any]) -> str:
    """issue 16's figures against their targets."""
    fleet = result["fleet"]
    t, runs, mem = fleet["timings_s"], fleet["runs_s"], fleet["memory"]
    stats = fleet["train_from_stats"]

    def spread(name: str) -> str:
        return f"{t[name]:.2f} s ({min(runs[name]):.1f}–{max(runs[name]):.1f} s)"

    def met(ok: bool) -> str:
        return "met" if ok else "not met"

    rows = [
        (f"`extract`, {fleet['logs']} logs, `--jobs 1`", spread("jobs1"), ""),
        (
            "`--jobs 2` (`speedup_jobs2`)",
            f"{spread('jobs2')}: **{fleet['speedup_jobs2']:.2f}×**",
            f"≥ 1.8× — {met(fleet['speedup_jobs2'] >= 1.8)}",
        ),
        (
            "reference: two independent `--jobs 1` processes at once, half the bytes each "
            "(`speedup_split2`)",
            f"{spread('split2')}: **{fleet['speedup_split2']:.2f}×**",
            "",
        ),
        (
            "2-worker `LocalCluster` (`speedup_dask2`)",
            f"{spread('dask2')}: **{fleet['speedup_dask2']:.2f}×**",
            f"≥ 1.6× — {met(fleet['speedup_dask2'] >= 1.6)}",
        ),
        (
            f"peak RSS of `extract --stats`, {fleet['logs']} logs / 1 log",
            f"{mem['stats_peak_rss_mb_all_logs']:.1f} / {mem['stats_peak_rss_mb_one_log']:.1f} "
            f"MiB: **{mem['ratio']:.2f}×**",
            f"≤ 1.2× — {met(mem['ratio'] <= 1.2)}",
        ),
        (
            f"`train` from {stats['samples'] / 1e6:.0f} M samples' statistics",
            f"**{stats['seconds']:.2f} s**, **{stats['peak_rss_mb']:.0f} MiB** "
            f"(the {fleet['logs']} logs' own: {stats['baseline']['seconds']:.2f} s, "
            f"{stats['baseline']['peak_rss_mb']:.0f} MiB)",
            f"≤ 2 s — {met(stats['seconds'] <= 2.0)}; ≤ 1 GB — {met(stats['peak_rss_mb'] <= 1024)}",
        ),
    ]
    lines = ["| figure | measured | target (issue 16) |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


TABLES: dict[str, tuple[str, str, Callable[[dict[str, Any]], str]]] = {
    "stages-table": ("performance.md", "stages.json", stages_table),
    "maps-table": ("performance.md", "maps.json", maps_table),
    "maps-wins": ("performance.md", "maps.json", wins_table),
    "ring-table": ("performance.md", "maps.json", ring_table),
    "ring-wins": ("performance.md", "maps.json", ring_wins_table),
    "train-table": ("models.md", "stages.json", train_table),
    "fleet-table": ("fleet.md", "fleet.json", fleet_table),
}


def render(text: str, doc: str) -> str:
    """``text`` (the doc ``doc``, e.g. "performance.md") with its marked tables rendered."""
    for name, (home, source, table) in TABLES.items():
        if home != doc:
            continue
        result = json.loads((RESULTS / source).read_text(encoding="utf-8"))
        pattern = re.compile(rf"(<!-- {name}:begin -->\n)(?:.*?\n)?(<!-- {name}:end -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"docs/{doc} lacks the markers of {name}")
        rendered = table(result).replace("\\", "\\\\")  # literal in the replacement
        text = pattern.sub(rf"\g<1>{rendered}\n\g<2>", text)
    return text


def main() -> None:
    for doc in sorted({home for home, _, _ in TABLES.values()}):
        path = DOCS / doc
        path.write_text(render(path.read_text(encoding="utf-8"), doc), encoding="utf-8")


if __name__ == "__main__":
    main()
