"""The reproduction's figures (docs/figures/paper-*.png)."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .numbers import Run, interp_truth  # noqa: E402
from .turns import AXES, DISC  # noqa: E402


def save(fig, path: Path) -> None:
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig_accel(run: Run, n: dict, path: Path) -> None:
    fig, axs = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True)
    for a, ax in enumerate(axs):
        ax.plot(n["sd_t"], n["sd_e"][:, a] + interp_truth(n["sd_t"], run.t_s, run.truth_accel)[:, a],
                color="tab:orange", lw=0.6, alpha=0.7, label="fixed accelerometer (strapdown)")
        ax.plot(n["qt_t"], n["qt_e"][:, a] + interp_truth(n["qt_t"], run.t_s, run.truth_accel)[:, a],
                color="tab:blue", lw=0.8, label="rotating structure (quarter-turn, two discs)")
        ax.plot(run.t_s, run.truth_accel[:, a], color="black", lw=1.2, label="truth")
        ax.set_ylabel(f"$A_{AXES[a].lower()}$ (m/s$^2$)")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Table 1 scene: true and estimated body specific force per axis")
    fig.legend(*axs[0].get_legend_handles_labels(), loc="upper center", ncol=3, fontsize=9,
               bbox_to_anchor=(0.5, 0.955))
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    save(fig, path)


def fig_error(n: dict, path: Path) -> None:
    fig, axs = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True)
    for a, ax in enumerate(axs):
        ax.plot(n["sd_t"], n["sd_e"][:, a], color="tab:orange", lw=0.5, alpha=0.6,
                label=f"fixed (strapdown): mean {n['sd_mean'][a]:+.3f} m/s$^2$, "
                      f"trend {n['sd_slope'][a] * 1e3:+.2f} mm/s$^3$")
        ax.plot(n["sd_t"], n["sd_icpt"][a] + n["sd_slope"][a] * n["sd_t"], color="saddlebrown", lw=1.5, ls="--")
        ax.plot(n["qt_t"], n["qt_e"][:, a], color="tab:blue", lw=0.6,
                label=f"rotating (quarter-turn): mean {n['qt_mean'][a]:+.4f} m/s$^2$, "
                      f"trend {n['qt_slope'][a] * 1e3:+.3f} mm/s$^3$")
        ax.plot(n["qt_t"], n["qt_icpt"][a] + n["qt_slope"][a] * n["qt_t"], color="navy", lw=1.5, ls="--")
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_ylabel(f"error in $A_{AXES[a].lower()}$ (m/s$^2$)")
        ax.legend(loc="upper left", fontsize=8)
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Estimation error against truth: rotating structure vs fixed sensors (dashed: linear trend)")
    fig.tight_layout()
    save(fig, path)


def fig_noise(n: dict, path: Path) -> None:
    fig, (ax, axh) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1.5, 1]})
    series = [("one disc: the cos half-difference", lambda a: n["single"][a][0][1].var(ddof=1), "tab:red"),
              ("one disc: the sin half-difference (the other disc)", lambda a: n["single"][a][1][1].var(ddof=1),
               "salmon"),
              ("two-disc average (estimator)", lambda a: n["qt_var"][a], "tab:blue"),
              ("fixed sensor, per sample", lambda a: n["sd_var"][a], "tab:orange"),
              ("fixed sensor, mean of a turn's 4 samples", lambda a: n["sd_var_turn"][a], "gold")]
    width = 0.16
    for s, (label, f, color) in enumerate(series):
        ax.bar(np.arange(3) + (s - 2) * width, [f(a) for a in range(3)], width, label=label, color=color)
    sigma2 = n["var"].mean()
    for value, text, ls in ((sigma2, r"$\sigma^2$", "-"), (sigma2 / 2, r"$\sigma^2/2$ (eq 43)", "--"),
                            (sigma2 / 4, r"$\sigma^2/4$ (eq 44)", ":")):
        ax.axhline(value, color="black", ls=ls, lw=1)
        ax.text(-0.48, value, text, va="bottom", ha="left", fontsize=9)
    ax.set_xlim(-0.5, 2.5)
    ax.set_ylim(0, 1.45 * n["var"].max())
    ax.set_xticks(range(3), [f"body {c}" for c in AXES])
    ax.set_ylabel("error variance ((m/s$^2$)$^2$)")
    ax.set_title("Error variance per axis (bias and drift removed from the fixed sensor)")
    ax.legend(fontsize=8, loc="upper center", ncol=2)
    e1, e2 = n["single"][0][0][1], n["qt_e"][:, 0]
    lim = 4 * math.sqrt(sigma2 / 2)
    bins = np.linspace(-lim, lim, 41)
    axh.hist(e1, bins, density=True, alpha=0.5, color="tab:red",
             label=f"one disc ({DISC[n['single'][0][0][0]]}): var {e1.var(ddof=1):.4f}")
    axh.hist(e2, bins, density=True, alpha=0.5, color="tab:blue", label=f"two-disc average: var {e2.var(ddof=1):.4f}")
    x = np.linspace(-lim, lim, 400)
    for v, color, text in ((sigma2 / 2, "darkred", r"N(0, $\sigma^2/2$)"), (sigma2 / 4, "navy", r"N(0, $\sigma^2/4$)")):
        axh.plot(x, np.exp(-x ** 2 / (2 * v)) / math.sqrt(2 * math.pi * v), color=color, lw=1.5, label=text)
    axh.set_xlabel("error in $A_x$ (m/s$^2$)")
    axh.set_ylabel("probability density (1/(m/s$^2$))")
    axh.set_title("Error distribution, body X")
    axh.legend(fontsize=8)
    fig.suptitle("Noise: one disc (single half-difference) vs the two-disc average; "
                 f"$\\sigma^2$ = {sigma2:g} (m/s$^2$)$^2$")
    fig.tight_layout()
    save(fig, path)


def fig_indices(n: dict, path: Path) -> None:
    fig, axs = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    styles = {"derived": ("tab:blue", "-"), "eq25-26": ("tab:red", "-"), "eq31-38": ("tab:green", "--")}
    for row, a in enumerate((1, 2)):
        ax = axs[row]
        ax.plot(n["t_turn"], n["variants"]["derived"]["truth"][:, a], color="black", lw=1.2, label="truth")
        for key, (color, ls) in styles.items():
            v = n["variants"][key]
            ax.plot(n["t_turn"], v["est"][:, a], color=color, lw=0.9, ls=ls,
                    label=f"{v['label']}: mean error {v['mean'][a]:+.3f} m/s$^2$")
        ax.set_ylabel(f"$A_{AXES[a].lower()}$ (m/s$^2$)")
        ax.legend(fontsize=8, loc="center right")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Two-disc estimate from the raw samples: sample pairs as typeset vs derived from eqs 12-14")
    fig.tight_layout()
    save(fig, path)


def fig_rate(rate: dict, path: Path) -> None:
    fig, axs = plt.subplots(2, 3, figsize=(14, 8), sharex=True)
    for k, p in enumerate(rate["axes"]):
        ax = axs[0, k]
        ax.plot(p["t"], p["ddc"], ".", ms=2.5, color="tab:gray", label="measured (mean of a turn's 4 samples)")
        ax.plot(p["t"], p["physics_ddc"], color="tab:green", lw=1.4, label=r"physics: $-r\,((w+\Omega)^2 - w^2)$")
        ax.set_title(f"rate steps about body {AXES[k]}: {DISC[k]}")
        ax.set_ylabel("DC level change from rest (m/s$^2$)")
        ax.grid(alpha=0.3)
        ax = axs[1, k]
        ax.plot(p["t"], p["om"], color="black", lw=1.2, label="truth")
        ax.plot(p["est_t"], p["est_om"], ".", ms=2.5, color="tab:blue",
                label="estimator (bias - r (w + $\\Omega$)$^2$, at-rest calibration)")
        ax.plot(p["t"], p["eq53"], "x", ms=3, color="tab:red",
                label=r"paper eq 53: $\sqrt{\Delta b\, r / 2m}$, best-fit $m$")
        ax.set_ylabel(f"rate about {AXES[k]} (rad/s)")
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    handles = [h for ax in axs[:, 0] for h in ax.get_legend_handles_labels()[0]]
    labels = [lb for ax in axs[:, 0] for lb in ax.get_legend_handles_labels()[1]]
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=9, markerscale=3)
    fig.suptitle(f"Rate from the DC level (r = {rate['r'] * 1e3:g} mm, w = {rate['axes'][0]['w']:g} rad/s): "
                 f"measured and physics vs the paper's eqs 51-53 (best-fit m = {rate['m_fit']:.3g} kg)")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save(fig, path)
