"""PNG charts of the benchmark: accuracy against throughput and against latency, one marker per
configuration, one panel per scene, the Pareto front drawn and its members labelled."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .configs import bench_methods  # noqa: E402
from .machine import machine_line  # noqa: E402
from .pareto import pareto_front  # noqa: E402

CHARTS = {
    "bench-accuracy-throughput.png": ("samples_per_s", "throughput (samples/s, one thread)", True),
    "bench-accuracy-latency.png": ("latency_s", "latency: group delay after a 1 m/s^2 step (s)", False),
}
"""File -> (record key on x, axis label, larger is better)."""


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _panel(ax, recs: list[dict], key: str, xlabel: str, larger_better: bool) -> None:
    recs = [r for r in recs if _finite(r[key]) and _finite(r["rms_error_m_s2"]) and r["rms_error_m_s2"] > 0]
    for spec in bench_methods():  # each method in the style it declares
        pts = [r for r in recs if r["method"] == spec.name]
        if pts:
            ax.scatter([r[key] for r in pts], [r["rms_error_m_s2"] for r in pts], marker=spec.style.marker,
                       c=spec.style.colour, s=28, label=spec.name, alpha=0.85, edgecolors="none")
    if recs:
        x = np.array([r[key] for r in recs])
        y = np.array([r["rms_error_m_s2"] for r in recs])
        front = pareto_front(-x if larger_better else x, y)
        ax.plot(x[front], y[front], "k--", lw=1, label="Pareto front", zorder=0)
        for i in front:
            ax.annotate(recs[i]["label"], (x[i], y[i]), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)


def write_charts(records: list[dict], out_dir: Path) -> list[Path]:
    """The two charts into out_dir; returns their paths."""
    scenes = list(dict.fromkeys(r["scene"] for r in records))
    machine = machine_line(records[0]["machine"]) if records else ""
    paths = []
    for name, (key, xlabel, larger_better) in CHARTS.items():
        fig, axes = plt.subplots(1, len(scenes), figsize=(5.2 * len(scenes), 4.6), squeeze=False)
        for ax, scene in zip(axes[0], scenes):
            recs = [r for r in records if r["scene"] == scene]
            _panel(ax, recs, key, xlabel, larger_better)
            sampling = recs[0]["sampling"] if recs else ""
            ax.set_title(f"{scene} ({sampling}, {recs[0]['duration_s']:g} s)" if recs else scene, fontsize=10)
        axes[0][0].set_ylabel("RMS error against truth (m/s^2)")
        axes[0][0].legend(fontsize=7, loc="best")
        fig.suptitle("Estimator accuracy against " + ("throughput" if larger_better else "latency"), fontsize=12)
        fig.text(0.5, 0.005, f"machine: {machine}", ha="center", va="bottom", fontsize=7)
        fig.tight_layout(rect=(0, 0.03, 1, 0.95))
        path = out_dir / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
