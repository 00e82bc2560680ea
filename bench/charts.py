"""PNG charts of the benchmark: accuracy against throughput and against latency, one marker per
configuration, one panel per scene, the Pareto front drawn and its members labelled; on the
latency charts an offline method (no estimate before the record ends) sits in a column of its own."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import EngFormatter, FuncFormatter, LogLocator, NullFormatter  # noqa: E402

from estimator import method_spec  # noqa: E402

from .configs import bench_methods  # noqa: E402
from .machine import machine_line  # noqa: E402
from .pareto import pareto_front  # noqa: E402

OFFLINE_GAP = 4.0
"""The offline column sits this factor right of the slowest live configuration (log axis)."""


@dataclass(frozen=True)
class Axis:
    """One chart axis: the record key, its label, and whether larger is better."""

    key: str
    label: str
    larger_better: bool = False


THROUGHPUT = Axis("samples_per_s", "throughput (samples/s, one thread)", True)
LATENCY = Axis("latency_s", "latency: group delay after a 1 m/s^2 step (s)")
FULL_BAND = Axis("rms_error_m_s2", "RMS error against truth (m/s^2)")
IN_BAND = Axis("inband_rms_m_s2", "in-band RMS error (m/s^2, below w / 4 pi)")

CHARTS = {
    "bench-accuracy-throughput.png": (THROUGHPUT, FULL_BAND),
    "bench-accuracy-latency.png": (LATENCY, FULL_BAND),
}
"""Standard scenes: file -> (x, y)."""
MOTION_CHARTS = {
    "bench-inband-throughput.png": (THROUGHPUT, IN_BAND),
    "bench-inband-latency.png": (LATENCY, IN_BAND),
}
"""Real-motion scenes: file -> (x, y)."""


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _offline(r: dict, x: Axis) -> bool:
    """Drawn in the offline column: a method that cannot run live, without a latency."""
    return x is LATENCY and not _finite(r.get(x.key)) and not method_spec(r["method"]).causal


def _panel(ax, recs: list[dict], x: Axis, y: Axis = FULL_BAND) -> tuple:
    """Draw one scene; returns its labels to place, (ax, texts, x, y) (see save_figure)."""
    recs = [r for r in recs if (_finite(r.get(x.key)) or _offline(r, x)) and _finite(r.get(y.key)) and r[y.key] > 0]
    live = [r[x.key] for r in recs if _finite(r.get(x.key))]
    offline_at = max(live, default=1.0) * OFFLINE_GAP
    xs = np.array([r[x.key] if _finite(r.get(x.key)) else offline_at for r in recs])
    ys = np.array([r[y.key] for r in recs])
    for spec in bench_methods():  # each method in the style it declares
        sel = [i for i, r in enumerate(recs) if r["method"] == spec.name]
        if sel:
            ax.scatter(xs[sel], ys[sel], marker=spec.style.marker, c=spec.style.colour, s=42, label=spec.name,
                       alpha=0.85, edgecolors="none", zorder=3)
    labels: tuple = (ax, [], xs, ys)
    if recs:
        front = pareto_front(-xs if x.larger_better else xs, ys)
        ax.plot(xs[front], ys[front], "k--", lw=1, label="Pareto front", zorder=2)
        labels = (ax, [ax.text(xs[i], ys[i], recs[i]["label"], fontsize=6, zorder=4) for i in front], xs, ys)
    if any(_offline(r, x) for r in recs):
        ax.axvline(offline_at / math.sqrt(OFFLINE_GAP), color="0.6", lw=0.8, ls=":")
        ax.text(offline_at, 0.98, "offline", transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=7,
                color="0.35")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _readable_log_ticks(ax.xaxis, EngFormatter(unit="s", sep=" ") if x.key == "latency_s" else EngFormatter(sep=""))
    _readable_log_ticks(ax.yaxis, FuncFormatter(lambda v, _: f"{v:g}"))
    if any(_offline(r, x) for r in recs):
        ax.set_xlim(right=offline_at * OFFLINE_GAP)
    ax.set_xlabel(x.label)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    return labels


def save_figure(fig, title: str, machine: str, path: Path, legend_axes, labels=()) -> Path:
    """Title, one legend for the figure below the panels (never over data), the machine line at the
    foot; `labels` ((ax, texts, x, y) each) moved clear of each other and of the points once the
    layout is final (adjustText); written to path and closed."""
    from adjustText import adjust_text  # imported here: only the charts need it

    handles: dict = {}
    for ax in legend_axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    height = fig.get_figheight()
    rows = math.ceil(len(handles) / 7)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=min(len(handles), 7), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.25 / height))
    fig.suptitle(title, fontsize=12)
    fig.text(0.5, 0.005, f"machine: {machine}", ha="center", va="bottom", fontsize=7)
    fig.tight_layout(rect=(0, (0.45 + 0.25 * rows) / height, 1, 1 - 0.45 / height))
    for ax, texts, xs, ys in labels:
        if texts:
            adjust_text(texts, x=list(xs), y=list(ys), ax=ax, expand=(1.3, 1.6),
                        arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.4"})
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pareto_figure(records: list[dict], x: Axis, y: Axis, title: str, machine: str, path: Path) -> Path:
    """One panel per scene of records; written to path."""
    scenes = list(dict.fromkeys(r["scene"] for r in records))
    cols = 2 if len(scenes) == 4 else min(len(scenes), 3)
    rows = math.ceil(len(scenes) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.4 * cols, 4.4 * rows + 0.9), squeeze=False)
    for ax in axes.flat[len(scenes):]:
        ax.set_visible(False)
    labels = []
    for ax, scene in zip(axes.flat, scenes):
        recs = [r for r in records if r["scene"] == scene]
        labels.append(_panel(ax, recs, x, y))
        sampling = f"{recs[0]['sampling']}, " if "sampling" in recs[0] else ""
        ax.set_title(f"{scene} ({sampling}{recs[0]['duration_s']:g} s)", fontsize=10)
    for row in axes:
        row[0].set_ylabel(y.label)
    return save_figure(fig, title, machine, path, axes.flat, labels)


def _readable_log_ticks(axis, formatter) -> None:
    """Labels at powers of ten, and on a shorter axis at 3 (or 2 and 5) times them too, none on
    the minor ticks: matplotlib's own labels of a short log axis collide."""
    lo, hi = axis.get_view_interval()
    decades = math.log10(hi / lo)
    subs = (1.0,) if decades > 2.5 else (1.0, 3.0) if decades > 1.2 else (1.0, 2.0, 5.0)
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(formatter)
    axis.set_minor_formatter(NullFormatter())


def write_charts(records: list[dict], out_dir: Path) -> list[Path]:
    """The standard scenes' two charts into out_dir; returns their paths."""
    machine = machine_line(records[0]["machine"]) if records else ""
    return [pareto_figure(records, x, y, "Estimator accuracy against " + ("throughput" if x.larger_better else
                                                                           "latency"), machine, out_dir / name)
            for name, (x, y) in CHARTS.items()]


def write_motion_charts(records: list[dict], machine: str, out_dir: Path) -> list[Path]:
    """The real-motion scenes' two in-band charts into out_dir."""
    return [pareto_figure(records, x, y, "In-band error on real motion against " +
                          ("throughput" if x.larger_better else "latency (on a step added to each scene)"),
                          machine, out_dir / name)
            for name, (x, y) in MOTION_CHARTS.items()]
