"""PNG charts of the stability sweeps: per condition, each method's error (left) and the fraction
of its estimates that are valid (right) against the condition, floors and boundaries marked."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .conditions import DISC_HZ, Condition  # noqa: E402
from .configs import bench_methods  # noqa: E402
from .stability import FAIL_FACTOR, Boundary, Point  # noqa: E402


def _x(cond: Condition, pts: list[Point]) -> list[tuple[float, Point]]:
    """Points drawn on the x axis (a zero baseline has no place on a log axis: drawn as the floor)."""
    return [(p.value, p) for p in pts if not (cond.log_x and p.value <= 0)]


def write_condition_chart(cond: Condition, points: list[Point], bounds: list[Boundary], path: Path,
                          machine: str) -> Path:
    fig, (ax_e, ax_v) = plt.subplots(1, 2, figsize=(11, 4.2))
    for spec in bench_methods():  # each method in the style it declares
        method, marker, colour = spec.name, spec.style.marker, spec.style.colour
        pts = [p for p in points if p.method == method]
        if not pts:
            continue
        xy = _x(cond, pts)
        ax_e.plot([x for x, _ in xy], [p.score for _, p in xy], marker=marker, color=colour, label=method, lw=1.2,
                  ms=5)
        ax_v.plot([x for x, _ in xy], [p.valid_fraction for _, p in xy], marker=marker, color=colour, label=method,
                  lw=1.2, ms=5)
        b = next((b for b in bounds if b.method == method), None)
        if b is not None and math.isfinite(b.floor):
            ax_e.axhline(FAIL_FACTOR * b.floor, color=colour, lw=0.7, ls=":")
            if b.fails_at is not None and not (cond.log_x and b.fails_at <= 0):
                ax_e.axvline(b.fails_at, color=colour, lw=0.7, ls="--", alpha=0.6)
    if cond.name == "accel_freq":
        for f, text in ((DISC_HZ / 2, "w/2"), (DISC_HZ, "w"), (2 * DISC_HZ, "2w")):
            for ax in (ax_e, ax_v):
                ax.axvline(f, color="k", lw=0.6, alpha=0.4)
            ax_e.annotate(text, (f, 1), xycoords=("data", "axes fraction"), fontsize=7, va="top")
    for ax in (ax_e, ax_v):
        if cond.log_x:
            ax.set_xscale("log")
        ax.set_xlabel(f"{cond.title}" + (f" ({cond.unit})" if cond.unit else ""), fontsize=8)
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax_e.set_yscale("log")
    ax_e.set_ylabel("RMS error / sqrt(CRB)" if cond.normalised else "RMS error of valid estimates (m/s^2)")
    ax_e.set_title("error (dotted: twice the floor, dashed: first failure)", fontsize=9)
    ax_v.set_ylim(-0.03, 1.03)
    ax_v.set_ylabel("fraction of estimates valid")
    ax_v.set_title("validity", fontsize=9)
    handles, labels = ax_v.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.935), ncols=max(len(labels), 1),
               fontsize=8, frameon=False)  # above the panels: validity falls to the lower left too
    fig.suptitle(f"Stability: {cond.title}", fontsize=11)
    fig.text(0.5, 0.005, f"machine: {machine}", ha="center", va="bottom", fontsize=6)
    fig.tight_layout(rect=(0, 0.03, 1, 0.89))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
