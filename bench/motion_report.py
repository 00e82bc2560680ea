"""Markdown of the real-motion benchmark: how each number is defined, the ratios to quarter-turn
on every scene at a glance, one table per scene, the disc-rate trade."""
from __future__ import annotations

import math

from .inband import EDGE_S, GRID_HZ
from .metrics import WARMUP_S
from .realmotion import RANGE_SHARE, REFERENCE


def num(v, fmt: str = ".3g", scale: float = 1.0) -> str:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    return format(v * scale, fmt)


def triple(values, fmt: str = ".3f") -> str:
    """Three per-axis values as 'x / y / z'."""
    return " / ".join(num(v, fmt) for v in values)


def definitions() -> list[str]:
    return [
        f"- **in band**: truth and estimate low-passed below w / 4 pi (8 Hz at 100 rad/s; zero-phase 4th-order "
        f"Butterworth on a {GRID_HZ:g} Hz grid, each run of valid estimates interpolated onto it, {EDGE_S:g} s "
        "dropped at its ends), RMS per body axis over the grid points where both the method and "
        f"{REFERENCE.label} score (`bench/inband.py`); **/ qt** is the ratio to {REFERENCE.label}'s on the same "
        "points; **coverage** the share of the grid scored;",
        f"- **full band**: RMS per axis of all the valid estimates from t = {WARMUP_S:g} s against the true "
        f"specific force at each estimate's instant; **/ qt** its ratio to {REFERENCE.label}'s; **valid** the "
        "share of the estimates in that span that are valid;",
        "- **latency**: group delay (centroid of the impulse response) of the response to a 1 m/s^2 step added "
        "to the scene's own motion at t = 5 s, the difference of two runs with the same noise, each estimate "
        "timed when `update()` returns it and held until the next (a self-tuned method tunes on the scene's "
        "own data); offline: the method returns its estimates only when the record ends;",
        "- **samples/s**: rows of three discs per CPU second of the scored pass, one thread.",
    ]


def scene_table(recs: list[dict], notes: dict[str, str] | None = None) -> list[str]:
    """One scene: every configuration's numbers (with a note column when notes are given)."""
    note_head, note_rule = ("note | ", "---|") if notes is not None else ("", "")
    lines = [f"| configuration | {note_head}in band m/s^2 X / Y / Z | / qt | coverage | full band m/s^2 X / Y / Z "
             "| / qt | valid | latency ms | samples/s |",
             f"|---|{note_rule}---|---|---:|---|---|---:|---:|---:|"]
    for r in recs:
        note = f"{notes.get(r['label'], '')} | " if notes is not None else ""
        offline = not r["causal"] and num(r["latency_s"]) == "-"
        latency = "offline" if offline else num(r["latency_s"], ".0f", 1e3)
        lines.append(f"| {r['label']} | {note}{triple(r['inband_rms_axes_m_s2'], '.4f')} | "
                     f"{triple(r['inband_ratio_axes'], '.2f')} | {num(r['coverage'], '.0%')} | "
                     f"{triple(r['fullband_rms_axes_m_s2'], '.4f')} | {triple(r['fullband_ratio_axes'], '.2f')} | "
                     f"{num(r['valid_fraction'], '.1%')} | {latency} | {num(r['samples_per_s'], '.3g')} |")
    return lines


def ratio_matrix(records: list[dict], key: str) -> list[str]:
    """Configurations down, scenes across: each cell the per-axis ratios X / Y / Z of `key`."""
    scenes = list(dict.fromkeys(r["scene"] for r in records))
    by = {(r["label"], r["scene"]): r for r in records}
    lines = ["| configuration | " + " | ".join(scenes) + " |", "|---|" + "---|" * len(scenes)]
    for label in dict.fromkeys(r["label"] for r in records):
        cells = [triple(by[label, s][key], ".2f") if (label, s) in by else "-" for s in scenes]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def trade_table(trade: list[dict]) -> list[str]:
    rates = sorted({r["disc_rate_rad_s"] for r in trade})
    first = {w: next(r for r in trade if r["disc_rate_rad_s"] == w) for w in rates}
    lines = ["| method | " + " | ".join(f"{w:g} rad/s (r {first[w]['radius_m'] * 1e3:.2g} mm, band "
                                        f"{first[w]['band_edge_hz']:.0f} Hz)" for w in rates) + " |",
             "|---|" + "---:|" * len(rates)]
    for label in dict.fromkeys(r["label"] for r in trade):
        cells = []
        for w in rates:
            r = next((r for r in trade if r["label"] == label and r["disc_rate_rad_s"] == w), None)
            ratio = math.sqrt(sum(x * x for x in r["inband_ratio_axes"]) / 3) if r else math.nan
            cells.append(f"{num(r['inband_rms_m_s2'], '.4f') if r else '-'} ({num(ratio, '.2f')} x qt)")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def trade_text(scene: str) -> list[str]:
    return [f"The same flight ({scene}) with every disc at each rate and the radius that keeps r w^2 at "
            f"{RANGE_SHARE:g} x the accelerometers' full scale (r = {RANGE_SHARE:g} FS / w^2). A faster disc "
            "carries more of the motion (the band edge w / 4 pi moves up, so the in-band score takes in more of "
            "it) but a smaller radius makes the centripetal term, and with it the body rate, harder to see "
            "(its sensitivity 2 r w falls as 1 / w). Each cell: in-band RMS over the axes, m/s^2, and its "
            "ratio to quarter-turn's on the same run (RMS of the per-axis ratios)."]
