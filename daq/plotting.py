"""Pictures of a log (matplotlib): the accelerometer channels, the disc speeds and, where
present, estimates against truth. `plot_log` writes a file (Agg); `LivePlot` follows a running
acquisition in a window (or headless, for tests)."""
from __future__ import annotations

import math
import threading
import time
import warnings
from collections import deque
from pathlib import Path

import numpy as np

from daq.layout import LogReader, estimate_methods_in, read_estimates
from rigcore.batch import SampleBatch
from rigcore.constants import AXES
from rigcore.errors import UserError

MAX_POINTS = 1000
"""Longer series are drawn as per-bin min/max envelopes (readings) or bin means (the rest):
about one bin per pixel column of a panel (11 in at 100 dpi). Narrower bins would each cover a
fraction of the disc's period, and their edges would alias into moire."""
COLOURS = ("tab:red", "tab:green", "tab:blue")
FILE_BACKENDS = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")
"""matplotlib backends that draw into files only: with one of them a window cannot be shown."""
MARKED_EVENTS = {"gap": "tab:orange", "reboot": "tab:purple", "link_lost": "black", "reconnect": "tab:gray",
                 "at_speed": "tab:olive"}


def _bins(n: int, max_points: int) -> int:
    return max(1, math.ceil(n / max_points))


def _binned(values: np.ndarray, k: int, how: str) -> np.ndarray:
    """Per-bin reduction of (N, ...) values in bins of k rows (the last bin may be short)."""
    if k == 1:
        return values
    n = len(values)
    idx = np.arange(0, n, k)
    fn = {"min": np.minimum, "max": np.maximum, "mean": np.add}[how]
    out = fn.reduceat(values, idx, axis=0)
    if how == "mean":
        counts = np.diff(np.append(idx, n)).reshape(-1, *([1] * (values.ndim - 1)))
        out = out / counts
    return out


def _nan_binned_mean(values: np.ndarray, k: int) -> np.ndarray:
    if k == 1:
        return values
    finite = np.isfinite(values)
    total = _binned(np.where(finite, values, 0.0), k, "mean")
    share = _binned(finite.astype(float), k, "mean")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(share > 0, total / share, np.nan)


def _sample_series(log: LogReader, max_points: int) -> dict[str, np.ndarray]:
    """Time, accel min/max/mean and disc-rate means per bin, read in chunks."""
    n = log.n_samples
    k = _bins(n, max_points)
    chunk = k * max(1, 65536 // k)
    parts: dict[str, list] = {"t": [], "lo": [], "hi": [], "mean": [], "rate": []}
    for b in log.iter_batches(chunk):
        parts["t"].append(_binned(b.t_s, k, "mean"))
        parts["lo"].append(_binned(b.accel_m_s2, k, "min"))
        parts["hi"].append(_binned(b.accel_m_s2, k, "max"))
        parts["mean"].append(_binned(b.accel_m_s2, k, "mean"))
        parts["rate"].append(_binned(b.disc_rate_rad_s, k, "mean"))
    empty = {"t": np.empty(0), "lo": np.empty((0, 3)), "hi": np.empty((0, 3)), "mean": np.empty((0, 3)),
             "rate": np.empty((0, 3))}
    return {key: np.concatenate(v) if v else empty[key] for key, v in parts.items()} | {"k": k}


def _truth(log: LogReader, truth_path: Path | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t_s, accel, omega) of the truth: the log's own, or a simulated log's rows picked by the
    sample sequence numbers of this log's first segment (same scene and seed)."""
    if truth_path is None:
        return log.truth() if log.has_truth else None
    with LogReader(truth_path) as sim:
        if not sim.has_truth:
            raise UserError(f"--truth {truth_path}: has no /truth (only simulated logs carry it)")
        _check_same_scene(log, sim)
        n = log.n_samples
        seq = log.column("samples/seq", 0, n)[log.segments() == 0]
        t = log.column("samples/t", 0, n)[log.segments() == 0]
        keep = seq < sim.n_samples
        seq, t = seq[keep], t[keep]
        if not len(seq):
            return None
        _, accel, omega = sim.truth(int(seq[0]), int(seq[-1]) + 1)
        return t, accel[seq - seq[0]], omega[seq - seq[0]]


def _check_same_scene(log: LogReader, sim: LogReader) -> None:
    """A truth is this log's only if it comes from the same scene and seed: the emulator reports
    its scene's identity in its INFO (the log's `rig` attribute), and `rig sim` logs carry it too."""
    ids = [(r.rig_info.extra.get("scene_id") if r.rig_info else None) for r in (log, sim)]
    if None in ids:
        which = sim.path if ids[1] is None else log.path
        raise UserError(f"--truth {sim.path}: cannot tell whether it is the scene of {log.path}: {which} "
                        "carries no scene identity (it was not simulated or emulated here)")
    if ids[0] != ids[1]:
        raise UserError(f"--truth {sim.path}: another scene or seed than {log.path} recorded "
                        f"(scene identity {ids[1]}, not {ids[0]}): its truth is not this run's")


def _estimates(log: LogReader, estimates_path: Path | None) -> dict[str, dict[str, np.ndarray]]:
    out = {f"{m} (live)": log.estimates(m) for m in log.estimate_methods()}
    if estimates_path is not None:
        out |= {m: read_estimates(estimates_path, m) for m in estimate_methods_in(estimates_path)}
    return out


def plot_log(log_path: Path, out_path: Path, *, estimates_path: Path | None = None,
             truth_path: Path | None = None, max_points: int = MAX_POINTS) -> list[str]:
    """Draw a log into `out_path` (format from its suffix); returns the panel titles drawn."""
    fig, panels = draw_log(log_path, estimates_path=estimates_path, truth_path=truth_path, max_points=max_points)
    fig.savefig(out_path, dpi=100)
    return panels


def draw_log(log_path: Path, *, estimates_path: Path | None = None, truth_path: Path | None = None,
             max_points: int = MAX_POINTS):
    """The figure of a log (matplotlib Figure, Agg) and its panel titles."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    with LogReader(log_path) as log:
        n_samples = log.n_samples
        series = _sample_series(log, max_points)
        truth = _truth(log, truth_path)
        estimates = _estimates(log, estimates_path)
        events = [e for e in log.events() if e["kind"] in MARKED_EVENTS and math.isfinite(e["t_s"])]
    has_rate = truth is not None or any(np.isfinite(e["omega"]).any() for e in estimates.values())
    panels = ["accelerometers (m/s^2)", "disc rates (rad/s)"]
    if estimates or truth is not None:
        panels.append("body specific force (m/s^2)")
    if has_rate:
        panels.append("body rate (rad/s)")
    fig = Figure(figsize=(11, 2.6 * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    t = series["t"]
    for i, a in enumerate(AXES):
        c = COLOURS[i]
        if series["k"] > 1:  # each bin's extent: a line through bin means would alias (moire)
            axes[0].fill_between(t, series["lo"][:, i], series["hi"][:, i], color=c, alpha=0.25, lw=0)
            axes[0].plot(t, series["lo"][:, i], color=c, lw=0.8)
            axes[0].plot(t, series["hi"][:, i], color=c, lw=0.8, label=f"disc {a.upper()}")
        else:
            axes[0].plot(t, series["mean"][:, i], color=c, lw=0.8, label=f"disc {a.upper()}")
        axes[1].plot(t, series["rate"][:, i], color=c, lw=1.0, label=f"disc {a.upper()}")
    marked = {}
    for e in events:
        marked[e["kind"]] = axes[0].axvline(e["t_s"], color=MARKED_EVENTS[e["kind"]], lw=0.8, ls=":")
    if series["k"] > 1:
        axes[0].set_title(f"min and max of every {series['k']} samples", loc="right", fontsize=8)
    sources = _estimate_panels(axes[2:], estimates, truth, max_points, has_rate) if len(panels) > 2 else {}
    for ax, title in zip(axes, panels):
        ax.set_title(title, loc="left", fontsize=10)
        ax.grid(True, alpha=0.3)
    _outside_legend(axes[0], list(axes[0].get_legend_handles_labels()[0])
                    + [Line2D([], [], color=line.get_color(), lw=0.8, ls=":", label=kind)
                       for kind, line in marked.items()])
    _outside_legend(axes[1], axes[1].get_legend_handles_labels()[0])
    for ax, drawn in zip(axes[2:], sources.values()):
        _outside_legend(ax, [Line2D([], [], color=c, lw=1.5, label=a.upper()) for a, c in zip(AXES, COLOURS)]
                        + [Line2D([], [], color="0.3", **style, label=name) for name, style in drawn.items()])
    axes[-1].set_xlabel("device time (s)")
    fig.suptitle(f"{Path(log_path).name}: {n_samples} samples", fontsize=11)
    return fig, panels


def _outside_legend(ax, handles: list) -> None:
    """A legend beside the panel, never over its data."""
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False,
              borderaxespad=0.0, handlelength=2.5)


def _estimate_panels(axes, estimates: dict, truth, max_points: int, has_rate: bool) -> dict[str, dict]:
    """Estimates (and truth) on the force and rate panels: colour is the axis, line style the
    source. Returns, per panel, the sources drawn on it and their styles (for a legend of only
    what is drawn: a method that does not estimate the rate has no line on the rate panel)."""
    styles = ("-", "--", "-.", ":")
    drawn: dict[str, dict] = {"force": {}, "rate": {}}
    if truth is not None:
        tt, ta, tw = truth
        k = _bins(len(tt), max_points)
        style = {"lw": 4.0, "alpha": 0.25}
        for i, a in enumerate(AXES):  # truth: broad and pale under the estimates, in the axis colour
            axes[0].plot(_binned(tt, k, "mean"), _binned(ta[:, i], k, "mean"), color=COLOURS[i], **style)
            if has_rate:
                axes[1].plot(_binned(tt, k, "mean"), _binned(tw[:, i], k, "mean"), color=COLOURS[i], **style)
        drawn["force"]["truth"] = drawn["rate"]["truth"] = style
    for j, (name, e) in enumerate(estimates.items()):
        k = _bins(len(e["t"]), max_points)
        te = _binned(e["t"], k, "mean")
        style = {"ls": styles[j % len(styles)], "lw": 1.0}
        rate = has_rate and bool(np.isfinite(e["omega"]).any())
        for i in range(3):
            axes[0].plot(te, _nan_binned_mean(e["accel"][:, i], k), color=COLOURS[i], **style)
            if rate:
                axes[1].plot(te, _nan_binned_mean(e["omega"][:, i], k), color=COLOURS[i], **style)
        drawn["force"][name] = style
        if rate:
            drawn["rate"][name] = style
    return drawn if has_rate else {"force": drawn["force"]}


class LivePlot:
    """The channels, disc rates and live estimates of the last `window_s` seconds, redrawn at
    most every `refresh_interval_s`. `batch` may be called from another thread than the one that
    draws (`refresh`, `pause`, `close`: the GUI's). `interactive=False` draws on an Agg canvas."""

    def __init__(self, methods: tuple[str, ...] = (), *, window_s: float = 10.0, max_points: int = 1000,
                 refresh_interval_s: float = 0.5, interactive: bool = True) -> None:
        import matplotlib

        if not interactive:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        self._plt = plt
        self.window_s = window_s
        self.max_points = max_points
        self.refresh_interval_s = refresh_interval_s
        self.fig, axes = plt.subplots(3 if methods else 2, 1, sharex=True, figsize=(10, 7))
        self.axes = list(axes)
        self._samples: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._est: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._seen: dict[str, object] = {}
        self._lock = threading.Lock()
        self._stride: int | None = None
        self._skip = 0
        self._last_draw = -math.inf
        self.draws = 0
        self.accel_lines = [self.axes[0].plot([], [], color=c, lw=0.8, label=f"disc {a}")[0]
                            for a, c in zip(AXES, COLOURS)]
        self.rate_lines = [self.axes[1].plot([], [], color=c, lw=1.0, label=f"disc {a}")[0]
                           for a, c in zip(AXES, COLOURS)]
        self.estimate_lines = ([self.axes[2].plot([], [], color=c, lw=1.0, marker=".", ms=3, label=f"{a}")[0]
                                for a, c in zip(AXES, COLOURS)] if methods else [])
        titles = ["accelerometers (m/s^2)", "disc rates (rad/s)", f"{methods[0]} estimate (m/s^2)" if methods else ""]
        for ax, title in zip(self.axes, titles):
            ax.set_title(title, loc="left", fontsize=10)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=7, ncols=3)
        self.axes[-1].set_xlabel("device time (s)")
        self._method = methods[0] if methods else None
        self.backend = plt.get_backend()
        self.headless = self.backend.lower() in FILE_BACKENDS
        """No window can be shown (no display, or MPLBACKEND names a file backend)."""
        if interactive:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # a non-interactive backend cannot show
                plt.show(block=False)

    def batch(self, batch: SampleBatch, estimates: dict) -> None:
        """Keep the rows (thinned to about `max_points` per window) and any new estimates."""
        n = len(batch)
        if not n:
            return
        if self._stride is None and n > 1:
            dt = float(batch.t_s[-1] - batch.t_s[0]) / (n - 1)
            self._stride = max(1, math.ceil(self.window_s / max(dt, 1e-9) / self.max_points)) if dt > 0 else 1
        k = self._stride or 1
        start, self._skip = self._skip, (self._skip - n) % k  # every k-th row of the whole stream
        rows = (batch.t_s[start::k].copy(), batch.accel_m_s2[start::k].copy(),
                batch.disc_rate_rad_s[start::k].copy())
        if not len(rows[0]):
            return
        e = estimates.get(self._method) if self._method else None
        t_end = float(batch.t_s[-1])
        with self._lock:
            self._samples.append(rows)
            if e is not None and e is not self._seen.get(self._method):
                self._seen[self._method] = e
                self._est.append((e.t_s.copy(), e.accel_m_s2.copy()))
            while self._samples and self._samples[0][0][-1] < t_end - self.window_s:
                self._samples.popleft()
            while self._est and len(self._est[0][0]) and self._est[0][0][-1] < t_end - self.window_s:
                self._est.popleft()

    def refresh(self, force: bool = False) -> bool:
        """Redraw if due (or `force`); True if it drew."""
        now = time.monotonic()
        with self._lock:
            samples, est = list(self._samples), list(self._est)
        if not samples or (not force and now - self._last_draw < self.refresh_interval_s):
            return False
        self._last_draw = now
        t = np.concatenate([s[0] for s in samples])
        keep = t >= t[-1] - self.window_s
        t = t[keep]
        accel = np.concatenate([s[1] for s in samples])[keep]
        rate = np.concatenate([s[2] for s in samples])[keep]
        for i in range(3):
            self.accel_lines[i].set_data(t, accel[:, i])
            self.rate_lines[i].set_data(t, rate[:, i])
        if self.estimate_lines and est:
            te = np.concatenate([e[0] for e in est])
            ae = np.concatenate([e[1] for e in est])
            ae, te = ae[te >= t[-1] - self.window_s], te[te >= t[-1] - self.window_s]
            for i in range(3):
                self.estimate_lines[i].set_data(te, ae[:, i])
        for ax in self.axes:
            ax.relim()
            ax.autoscale_view()
        self.axes[0].set_xlim(max(float(t[0]), float(t[-1]) - self.window_s), float(t[-1]) + 1e-9)
        self.fig.canvas.draw_idle()
        self.fig.canvas.flush_events()
        self.draws += 1
        return True

    def pause(self, interval_s: float) -> None:
        """Let the window handle its events for `interval_s` (a plain wait without a window)."""
        self.fig.canvas.start_event_loop(interval_s)

    def close(self) -> None:
        """Draw the final state, then close the window."""
        self.refresh(force=True)
        self._plt.close(self.fig)
