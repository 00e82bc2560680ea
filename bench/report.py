"""docs/stability.md from a sweep: per condition the chart, every method's floor, measured and
predicted failure boundary, where it starts flagging, and why; then the contract checks."""
from __future__ import annotations

import math
import os
from pathlib import Path

from .conditions import BASE_NOISE_VAR, DISC_HZ, FULL_SCALE_M_S2, RADIUS_M, Condition, conditions
from .physics import expectation, sweep_timing
from .stability import AVAILABLE, FAIL_FACTOR, SWEEP_METHODS, Boundary, Point


def _v(x, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.3g}" + (f" {unit}" if unit else "")


def _span_samples(method: str) -> float:
    """Samples per disc behind one estimate in the sweep (a turn's for a method without a window)."""
    cfg, _ = SWEEP_METHODS[method]
    timing = sweep_timing(method)
    span = cfg.spec.span_s(cfg.typed_params(), timing)
    return (timing.turn_s if span is None else span) / timing.sample_period_s


def _fails(b: Boundary, unit: str) -> str:
    if b.fails_at is None:
        return "not within the sweep"
    if b.last_ok is None:
        return f"at the first value, {_v(b.fails_at, unit)}"
    return f"between {_v(b.last_ok)} and {_v(b.fails_at, unit)}"


def _past(b: Boundary) -> str:
    if b.fails_at is None:
        return "-"
    if not b.unflagged_failures:
        return "flagged"
    return "**not flagged** at " + ", ".join(_v(v) for v in b.unflagged_failures)


def condition_section(cond: Condition, bounds: list[Boundary], chart: Path, doc: Path, delays: dict,
                      duration_s: float) -> list[str]:
    rel = os.path.relpath(chart, doc.parent)
    unit = cond.unit
    metric = "RMS error / sqrt(CRB)" if cond.normalised else "RMS error (m/s^2)"
    lines = [f"## {cond.title}", "", f"![{cond.name}]({rel})", "",
             f"Swept: {', '.join(_v(v) for v in cond.values)} {unit}".rstrip() +
             (f"; floor at {_v(cond.baseline)}." if cond.baseline is not None else "; floor at the first value."),
             "", f"| method | floor ({metric}) | fails (> {FAIL_FACTOR:g} x floor) | predicted | flagged from "
             f"(< {AVAILABLE:.0%} valid) | past the boundary | why |", "|---|---:|---|---:|---|---|---|"]
    for b in bounds:
        exp = expectation(cond.name, b.method, b.floor, delays[b.method], duration_s, _span_samples(b.method))
        lines.append(f"| {b.method} | {_v(b.floor)} | {_fails(b, unit)} | {_v(exp.boundary, unit)} | "
                     f"{_v(b.flagged_from, unit) if b.flagged_from is not None else 'never'} | {_past(b)} | "
                     f"{exp.why} |")
    return lines + [""]


def _configs_text(delays: dict) -> list[str]:
    out = []
    for method, (cfg, sampling) in SWEEP_METHODS.items():
        where = "quarter-turn triggered samples" if sampling == "quarter-turn" else f"{sampling:g} samples/s"
        given = ", " + ", ".join(f"{k}={v}" for k, v in cfg.params) if cfg.params else ""
        out.append(f"- `{cfg.label}` (defaults{given})"
                   f" on {where}; group delay {delays[method] * 1e3:.1f} ms")
    return out


def summary_table(bounds: list[Boundary], conds: list[Condition]) -> list[str]:
    methods = list(SWEEP_METHODS)
    lines = ["| condition | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for cond in conds:
        cells = []
        for m in methods:
            b = next((b for b in bounds if b.condition == cond.name and b.method == m), None)
            if b is None:
                cells.append("-")
                continue
            text = "ok" if b.fails_at is None else f"fails at {_v(b.fails_at, cond.unit)}"
            if b.flagged_from is not None:
                text += f", flagged from {_v(b.flagged_from)}"
            if b.unflagged_failures:
                text += " (unflagged)"
            cells.append(text)
        lines.append(f"| {cond.name} | " + " | ".join(cells) + " |")
    return lines + [""]


def checks_section(points: list[Point]) -> list[str]:
    crashes = [p for p in points if p.crash]
    broken = [p for p in points if p.violations]
    lines = ["## Contract checks over the whole sweep", "",
             f"{len(points)} runs (method x condition x value). Checked on every estimate: a valid estimate has "
             "no NaN, an invalid one has NaN, every NaN carries a reason, times are finite; and no run raised.", ""]
    if not crashes and not broken:
        lines.append("No crash and no breach.")
    lines += ["", "The same checks run on a shorter sweep in `tests/test_stability_sweep.py`; the kalman "
              "covariance staying symmetric positive definite over 10^6 steps is "
              "`tests/test_estimator_kalman.py`."]
    for p in crashes:
        lines.append(f"- crash: {p.method} at {p.condition} = {_v(p.value)}: `{p.crash}`")
    for p in broken:
        lines.append(f"- breach: {p.method} at {p.condition} = {_v(p.value)}: {'; '.join(p.violations)}")
    return lines + [""]


def stopped_section(points: list[Point]) -> list[str]:
    """What a stopped disc does, with the sweep's own numbers for the disc about Z at 0 rad/s."""
    lines = ["## A stopped disc", "",
             "Each body axis is seen by two discs (X by the discs about Z and Y, Y by Z and X, Z by Y and X). "
             "What is valid then:", "",
             "- one disc stopped (or below `min_rate_rad_s`): every axis is still seen by one disc, so the "
             "estimates stay **valid**; the two axes that lost a disc come from the other disc alone (their "
             "variance doubles, no bias) and `reason` carries `DISC_STOPPED` to say a disc was left out;",
             "- two discs stopped: the axis only those two see is unobservable: NaN, the estimate **invalid** "
             "(`valid` = False) with `DISC_STOPPED`; the two axes the spinning disc sees keep their values;",
             "- all three stopped: demod and kalman give every estimate NaN, invalid, `DISC_STOPPED`; "
             "quarter-turn gives no row at all while no disc completes a turn (silence rather than a flag; "
             "kept as an expected failure in the tests).", "",
             "The disc about Z stopped, against all three at 100 rad/s (sweep above; RMS error per axis, m/s^2):", "",
             "| method | X at 100 | X at 0 | Y at 100 | Y at 0 | Z at 100 | Z at 0 | valid at 0 |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for method in SWEEP_METHODS:
        run = {p.value: p for p in points if p.condition == "disc_z_rate" and p.method == method}
        if 100.0 not in run or 0.0 not in run or not run[0.0].rms_error_axes_m_s2:
            continue
        a, b = run[100.0].rms_error_axes_m_s2, run[0.0].rms_error_axes_m_s2
        lines.append(f"| {method} | {_v(a[0])} | {_v(b[0])} | {_v(a[1])} | {_v(b[1])} | {_v(a[2])} | {_v(b[2])} | "
                     f"{run[0.0].valid_fraction:.0%} |")
    lines += ["", "`tests/test_stability_graceful.py` checks one, two and three stopped discs for every method.", ""]
    return lines


def stability_markdown(points: list[Point], bounds: list[Boundary], delays: dict, charts: dict[str, Path],
                       doc: Path, command: str, machine: str, duration_s: float, quick: bool) -> str:
    conds = [c for c in conditions(quick) if c.name in charts]
    lines = [
        "# Stability: where each method fails",
        "",
        f"Generated by `{command}` (numbers from that run; machine: {machine}).",
        "",
        "Base scene: `scenes/white-noise-4k.toml` (level, at rest, three discs at 100 rad/s, "
        f"r = {RADIUS_M * 1e3:g} mm, "
        f"white noise sigma^2 = {BASE_NOISE_VAR:g} (m/s^2)^2 per sample) with an 8 g full scale "
        f"({FULL_SCALE_M_S2:.2f} m/s^2) that clips, {duration_s:g} s per point; one condition changed at a "
        f"time. The disc frequency is {DISC_HZ:.2f} Hz. Methods, each with its defaults:",
        "",
        *_configs_text(delays),
        "",
        "How to read the tables:",
        f"- **floor**: the method's error at the benign value; **fails**: the first swept value whose error "
        f"exceeds {FAIL_FACTOR:g} x the floor (RMS over the three axes of the valid estimates that refer to "
        "t >= 1 s, against the true specific force);",
        "- **predicted**: the value where the first-order error model of `bench/physics.py` adds "
        f"sqrt({FAIL_FACTOR:g}^2 - 1) x floor in quadrature ('-': no boundary expected, or no closed form);",
        f"- **flagged from**: the first value where fewer than {AVAILABLE:.0%} of the estimates are valid: the "
        "method says it cannot estimate (the reasons are in the charts' data);",
        "- **past the boundary**: whether the failures are flagged; **not flagged** means estimates marked "
        "valid with an error above the limit: confident garbage, or a limit no flag can express (bandwidth).",
        "",
        "## Summary",
        "",
        *summary_table(bounds, conds),
    ]
    for cond in conds:
        lines += condition_section(cond, [b for b in bounds if b.condition == cond.name], charts[cond.name], doc,
                                   delays, duration_s)
    lines += [*stopped_section(points), *checks_section(points)]
    return "\n".join(lines)
