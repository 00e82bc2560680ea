"""PNG charts of the real-motion benchmark: each method's error spectrum per axis (with the
motion's own spectrum, the band edge and the disc frequency), and the disc-rate/radius trade."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from estimator import method_spec  # noqa: E402

from .charts import save_figure  # noqa: E402
from .realmotion import RANGE_SHARE  # noqa: E402

AXES = "XYZ"


def _style(method: str) -> dict:
    """The method's declared marker and colour; an offline method's line dashed."""
    spec = method_spec(method)
    return {"color": spec.style.colour, "marker": spec.style.marker, "markevery": 0.12, "markersize": 4,
            "ls": "-" if spec.causal else "--"}


def write_psd_chart(psd: dict, band_edge_hz: dict, machine: str, path: Path) -> Path:
    """One row per scene, one column per body axis: each method's error PSD against frequency."""
    scenes = list(psd)
    fig, axes = plt.subplots(len(scenes), 3, figsize=(14.0, 3.6 * len(scenes) + 1.2), squeeze=False, sharex=True)
    for row, scene in zip(axes, scenes):
        edge = band_edge_hz[scene]
        for i, ax in enumerate(row):
            truth = psd[scene]["truth"]
            ax.loglog(truth["f_hz"][1:], truth["psd"][i][1:], color="0.7", lw=2.2, label="the motion itself (truth)")
            for label, entry in psd[scene].items():
                if label != "truth":
                    ax.loglog(entry["f_hz"][1:], entry["psd"][i][1:], lw=1.1, label=label, **_style(entry["method"]))
            lines = [v for e in psd[scene].values() if e is not truth for v in e["psd"][i][1:] if v > 0]
            if lines:  # the methods' errors set the range, not the motion's steep fall beyond its top frequency
                ax.set_ylim(bottom=0.3 * float(np.percentile(lines, 1)))
            ax.axvline(edge, color="k", ls="--", lw=0.8, label=f"band edge w / 4 pi ({edge:.1f} Hz)")
            ax.axvline(2.0 * edge, color="k", ls=":", lw=0.8, label=f"disc frequency ({2.0 * edge:.1f} Hz)")
            ax.set_title(f"{scene}: {AXES[i]}", fontsize=10)
            ax.grid(True, which="both", lw=0.3, alpha=0.5)
        row[0].set_ylabel("error PSD ((m/s^2)^2/Hz)")
    for ax in axes[-1]:
        ax.set_xlabel("frequency (Hz)")
    return save_figure(fig, "Error spectrum of each method's valid estimates (Welch, 200 Hz grid)", machine, path,
                       axes[-1])


def write_trade_chart(trade: list[dict], scene: str, machine: str, path: Path) -> Path:
    """In-band error (left) and its ratio to quarter-turn (right) against the disc rate, with the
    radius that keeps r w^2 at RANGE_SHARE of full scale under each rate."""
    rates = sorted({r["disc_rate_rad_s"] for r in trade})
    radius = {r["disc_rate_rad_s"]: r["radius_m"] for r in trade}
    edge = {r["disc_rate_rad_s"]: r["band_edge_hz"] for r in trade}
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.0, 5.0))
    for label in dict.fromkeys(r["label"] for r in trade):
        pts = sorted((r for r in trade if r["label"] == label), key=lambda r: r["disc_rate_rad_s"])
        w = [r["disc_rate_rad_s"] for r in pts]
        style = dict(_style(pts[0]["method"]), markevery=1, markersize=6)
        left.plot(w, [r["inband_rms_m_s2"] for r in pts], lw=1.2, label=label, **style)
        right.plot(w, [math.sqrt(np.mean(np.square(r["inband_ratio_axes"]))) for r in pts], lw=1.2, **style)
    ticks = [f"{w:g}\nr {radius[w] * 1e3:.2g} mm\nband {edge[w]:.0f} Hz" for w in rates]
    for ax in (left, right):
        ax.set_xticks(rates, ticks, fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("disc rate (rad/s), radius, band edge w / 4 pi")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    left.set_ylabel("in-band RMS error (m/s^2)")
    right.set_ylabel("in-band error / quarter-turn's (RMS over the axes)")
    return save_figure(fig, f"Disc rate against radius: {scene}, r w^2 = {RANGE_SHARE:g} x full scale", machine,
                       path, [left])
