"""Aggregate runs into results.json (every run; per method the mean and a 95 % interval) and
table.md laid out like the paper's Tables 2 and 3."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from scipy import stats

from hil_sim.metric_keys import FAULT_KEYS, METHODS, METRIC_KEYS

_LABELS = {"no_comm": "no_comm", "broadcast_text": "broadcast_text (UNCAP w/o SPARE & fusion; LangCoop-like)",
           "no_spare": "no_spare (UNCAP w/o SPARE)", "images": "images (UNCAP w/ images)", "uncap": "uncap"}


def mean_ci(values: Sequence[float]) -> dict[str, float | int | None]:
    """Mean and a two-sided 95 % Student-t interval (None for fewer than 2 finite values)."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not xs:
        return {"mean": None, "ci95_low": None, "ci95_high": None, "n": 0}
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return {"mean": m, "ci95_low": None, "ci95_high": None, "n": 1}
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    half = stats.t.ppf(0.975, len(xs) - 1) * sd / math.sqrt(len(xs))
    return {"mean": m, "ci95_low": m - half, "ci95_high": m + half, "n": len(xs)}


def aggregate(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    by_method: dict[str, Any] = {}
    for method in sorted({r["method"] for r in runs}, key=lambda m: METHODS.index(m) if m in METHODS else 99):
        mine = [r for r in runs if r["method"] == method]
        by_method[method] = {key: mean_ci([r.get(key) for r in mine]) for key in METRIC_KEYS}
        by_method[method]["runs"] = len(mine)
    out = {"runs": list(runs), "by_method": by_method}
    conditions = list(dict.fromkeys(r.get("faults", "none") for r in runs))
    if conditions != ["none"]:  # fault conditions (uncap eval --faults): per condition, per method
        out["by_condition"] = {}
        for cond in conditions:
            mine = [r for r in runs if r.get("faults", "none") == cond]
            methods = sorted({r["method"] for r in mine}, key=lambda m: METHODS.index(m) if m in METHODS else 99)
            out["by_condition"][cond] = {
                m: {**{key: mean_ci([r.get(key) for r in mine if r["method"] == m]) for key in METRIC_KEYS + FAULT_KEYS},
                    "runs": sum(r["method"] == m for r in mine)} for m in methods}
    return out


def _cell(agg: dict[str, Any], key: str, fmt: str, pct: bool = False) -> str:
    m = agg[key]["mean"]
    if m is None:
        return "--"
    lo, hi = agg[key]["ci95_low"], agg[key]["ci95_high"]
    text = format(m, fmt) + ("%" if pct else "")
    return text if lo is None else f"{text} [{format(lo, fmt)}, {format(hi, fmt)}]"


def table_markdown(results: dict[str, Any]) -> str:
    rows = results["by_method"]
    out = ["Table 2 (driving and bandwidth; mean [95 % interval] over runs)", "",
           "| method | runs | DS | RC | IP | TB (KB) | collisions | min dist (m) |",
           "|---|---|---|---|---|---|---|---|"]
    for method, agg in rows.items():
        out.append(f"| {_LABELS.get(method, method)} | {agg['runs']} | {_cell(agg, 'driving_score', '.1f', True)} | "
                   f"{_cell(agg, 'route_completion', '.1f', True)} | {_cell(agg, 'infraction_penalty', '.0f', True)} | "
                   f"{_cell(agg, 'total_bandwidth_kb', '.1f')} | {_cell(agg, 'collisions', '.2f')} | "
                   f"{_cell(agg, 'min_distance_m', '.2f')} |")
    out += ["", "Table 3 (confidence and information gain; IG is mean PMI, natural log)", "",
            "| method | perception confidence | perception IG | decision confidence | decision IG |",
            "|---|---|---|---|---|"]
    for method, agg in rows.items():
        out.append(f"| {_LABELS.get(method, method)} | {_cell(agg, 'perception_confidence', '.2f')} | "
                   f"{_cell(agg, 'perception_ig', '.2f')} | {_cell(agg, 'decision_confidence', '.2f')} | "
                   f"{_cell(agg, 'decision_ig', '.2f')} |")
    out += ["", "Runtime", "", "| method | deadline misses | jitter p99 (ms) | planner p50 (ms) | planner p99 (ms) | "
            "shield overrides | bus load mean / peak (%) |", "|---|---|---|---|---|---|---|"]
    for method, agg in rows.items():
        out.append(f"| {method} | {_cell(agg, 'deadline_misses', '.1f')} | {_cell(agg, 'cycle_jitter_p99_ms', '.2f')} | "
                   f"{_cell(agg, 'planner_latency_p50_ms', '.0f')} | {_cell(agg, 'planner_latency_p99_ms', '.0f')} | "
                   f"{_cell(agg, 'shield_overrides', '.1f')} | {_cell(agg, 'bus_load_mean', '.1f')} / "
                   f"{_cell(agg, 'bus_load_peak', '.1f')} |")
    if "by_condition" in results:
        out += ["", "Fault conditions (uncap eval --faults; mean [95 % interval] over runs)", "",
                "| condition | method | runs | DS | RC | collisions | min dist (m) | rx rejected | fault-dropped | "
                "attack accepted / delivered |", "|---|---|---|---|---|---|---|---|---|---|"]
        for cond, methods in results["by_condition"].items():
            for method, agg in methods.items():
                acc, dlv = agg["attack_frames_accepted"]["mean"], agg["attack_frames_delivered"]["mean"]
                attack = "--" if not dlv else f"{acc:.0f} / {dlv:.0f}"
                out.append(f"| {cond} | {method} | {agg['runs']} | {_cell(agg, 'driving_score', '.1f', True)} | "
                           f"{_cell(agg, 'route_completion', '.1f', True)} | {_cell(agg, 'collisions', '.2f')} | "
                           f"{_cell(agg, 'min_distance_m', '.2f')} | {_cell(agg, 'rx_rejected', '.0f')} | "
                           f"{_cell(agg, 'fault_frames_dropped', '.0f')} | {attack} |")
    return "\n".join(out) + "\n"
