"""The real-motion benchmark: every configuration on the PX4 record (scenes/real-flight.toml) and
on generated flights (scenes/flight.toml, several seeds), each scored in band and full band
against quarter-turn, the paper's method, with its latency on a step added to that scene's own
motion (a self-tuned method's latency depends on the data it tuned on) and its throughput; the
error spectra of every method's defaults; the disc-rate/radius trade.

- in band: `bench.inband.compare` (error low-passed below w / 4 pi, on the grid points both the
  method and quarter-turn score; coverage = the share of the grid scored);
- full band: RMS error of all the valid estimates from t = 1 s, and its ratio to quarter-turn's;
- latency: `bench.benchmark.latency` on the scene's step test (NaN: the method returns its
  estimates only at finish(), offline);
- throughput: rows of three discs per CPU second of the scored pass (one thread).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from cluster import Task, Where, connect, run_tasks, values
from estimator import Inputs

from .benchmark import latency
from .configs import Config, bench_methods, config
from .inband import band_edge_hz, compare, error_psd, grid
from .metrics import rms, scored
from .runner import run_config, warm_up
from .scenes import SCENES_DIR, STEP_AT_S, SimRun, StepTest, build_scene, scene_toml, simulate, step_test

REFERENCE = config("quarter-turn")
"""The paper's method: every ratio is to it."""
QUICK_DURATION_S = 12.0
"""--quick: each scene's length (kalman warms up on its first 4 s)."""
DISC_RATES_RAD_S = (100.0, 150.0, 200.0, 250.0, 300.0)
RANGE_SHARE = 0.4
"""The disc-rate trade keeps r w^2 at this share of the accelerometers' full scale."""
TRADE_DURATION_S = {False: 30.0, True: 10.0}
"""The trade's flight length (full, quick)."""
TRADE_SEED = 101
TRADE_SCENE = f"scenes/flight.toml, seed {TRADE_SEED}"
STEP_TEST_AT_S = STEP_AT_S
"""Where each scene's step test puts its step."""


@dataclass(frozen=True)
class MotionScene:
    """One scene of the benchmark: a shipped scene file, with a seed of its own or the file's."""

    file: str
    seed: int | None = None

    @property
    def name(self) -> str:
        return self.file if self.seed is None else f"{self.file}-{self.seed}"

    def missing(self) -> str | None:
        """Why this scene cannot run here (the record it replays is absent), or None."""
        record = scene_toml(self.file).get("motion", {}).get("file")
        if record is None or (SCENES_DIR / record).exists():
            return None
        return (f"{self.name}: skipped: its record {(SCENES_DIR / record).resolve()} is not here (the real "
                "flight logs are kept outside the repository, in ../shared/data/real_flights)")

    def scene(self, duration_s: float | None = None):
        """The scene file with this seed (and cut to duration_s if given)."""
        return build_scene(self.file, {"seed": self.seed} if self.seed is not None else None,
                           {"duration_s": duration_s} if duration_s is not None else None)

    def run(self, duration_s: float | None = None) -> SimRun:
        return simulate(self.name, self.scene(duration_s))


MOTION_SCENES = (MotionScene("real-flight"), MotionScene("flight", 101), MotionScene("flight", 7),
                 MotionScene("flight", 8))
PSD_SCENES = ("real-flight", "flight-101")
"""The scenes whose error spectra are charted."""


def scenes_here() -> tuple[list[MotionScene], list[str]]:
    """(the scenes that can run here, a message for each one skipped)."""
    missing = {s.name: s.missing() for s in MOTION_SCENES}
    return [s for s in MOTION_SCENES if missing[s.name] is None], [m for m in missing.values() if m]


def default_configs() -> list[Config]:
    """Every registered method at its defaults (the error-spectrum chart's lines)."""
    return [config(s.name) for s in bench_methods()]


def _axes(v) -> list[float]:
    return [float(x) for x in v]


def _total(axes) -> float:
    """RMS over the three axes of per-axis RMS values."""
    return float(np.sqrt(np.mean(np.square(axes))))


def motion_record(cfg: Config, run: SimRun, reference, delay: tuple[float, float]) -> tuple[dict, object]:
    """(the results.json record of cfg on one real-motion scene, its estimates)."""
    cpu0 = time.process_time()
    est = run_config(cfg, run).estimates
    cpu = max(time.process_time() - cpu0, 1e-9)
    inband = compare(run, est, reference)
    err, valid_fraction = scored(est, run)
    full, full_ref = rms(err, axis=0), rms(scored(reference, run)[0], axis=0)
    record = {
        "method": cfg.method, "params": cfg.param_dict, "label": cfg.label, "scene": run.name,
        "duration_s": run.duration_s, "n_samples": len(run.samples), "band_edge_hz": band_edge_hz(run),
        "inband_rms_m_s2": _total(inband.rms_m_s2), "inband_rms_axes_m_s2": _axes(inband.rms_m_s2),
        "inband_reference_axes_m_s2": _axes(inband.reference_rms_m_s2),
        "inband_ratio_axes": _axes(inband.ratio), "coverage": inband.coverage,
        "fullband_rms_m_s2": float(rms(err)), "fullband_rms_axes_m_s2": _axes(full),
        "fullband_ratio_axes": _axes(full / full_ref), "valid_fraction": valid_fraction,
        "latency_s": delay[0], "settling_s": delay[1], "samples_per_s": len(run.samples) / cpu,
        "causal": cfg.spec.causal,
    }
    return record, est


def psd_entry(run: SimRun, cfg: Config, est) -> dict:
    f, p = error_psd(run, est)
    return {"method": cfg.method, "f_hz": [float(x) for x in f], "psd": [[float(x) for x in row] for row in p.T]}


def truth_psd(run: SimRun) -> dict:
    """The spectrum of the true specific force about its mean (what there is to estimate)."""
    from scipy.signal import welch

    at = grid(run)
    truth = run.truth_accel_m_s2(at)
    f, p = welch(truth - truth.mean(axis=0), fs=1.0 / (at[1] - at[0]), axis=0, nperseg=min(512, len(at)))
    return {"f_hz": [float(x) for x in f], "psd": [[float(x) for x in row] for row in p.T]}


def trade_scene(rate_rad_s: float, duration_s: float):
    """flight.toml (TRADE_SEED) with every disc at rate_rad_s and r = RANGE_SHARE x full scale / w^2."""
    full_scale = scene_toml("flight")["rig"]["accel_full_scale_m_s2"]
    radius_m = RANGE_SHARE * full_scale / rate_rad_s ** 2
    return build_scene("flight", {"duration_s": duration_s, "seed": TRADE_SEED, "rig": {
        "disc_rate_rad_s": rate_rad_s, "radius_m": radius_m, "max_rate_rad_s": max(200.0, 1.1 * rate_rad_s)}})


def disc_configs() -> list[Config]:
    """The methods on the discs, at their defaults (the trade's lines)."""
    return [config(s.name) for s in bench_methods() if s.inputs is Inputs.DISCS]


def trade_records(rate_rad_s: float, duration_s: float, configs: list[Config]) -> list[dict]:
    """One task: in-band error of each disc method against quarter-turn on a flight at one disc rate."""
    run = simulate(f"flight at {rate_rad_s:g} rad/s", trade_scene(rate_rad_s, duration_s))
    reference = run_config(REFERENCE, run).estimates
    out = []
    for cfg in configs:
        inband = compare(run, run_config(cfg, run).estimates, reference)
        out.append({"method": cfg.method, "label": cfg.label, "disc_rate_rad_s": rate_rad_s,
                    "radius_m": run.scene.discs[0].radius_m, "band_edge_hz": band_edge_hz(run),
                    "inband_rms_m_s2": _total(inband.rms_m_s2), "inband_rms_axes_m_s2": _axes(inband.rms_m_s2),
                    "inband_ratio_axes": _axes(inband.ratio), "coverage": inband.coverage})
    return out


@functools.lru_cache(maxsize=len(MOTION_SCENES))
def scene_run(ms: MotionScene, duration_s: float | None) -> SimRun:
    """A real-motion scene simulated whole (cut to duration_s if given), once per process."""
    return ms.run(duration_s)


@functools.lru_cache(maxsize=len(MOTION_SCENES))
def scene_step_test(ms: MotionScene, at_s: float) -> StepTest:
    """A real-motion scene's step test, once per process."""
    return step_test(ms.name, ms.scene(), at_s)


@functools.lru_cache(maxsize=len(MOTION_SCENES))
def scene_reference(ms: MotionScene, duration_s: float | None):
    """Quarter-turn's estimates on a scene, once per process (every ratio's denominator)."""
    return run_config(REFERENCE, scene_run(ms, duration_s)).estimates


_WARMED: set[Config] = set()
"""The configurations whose kernels this process has compiled (or loaded from numba's cache)."""


def scene_config(ms: MotionScene, cfg: Config, duration_s: float | None, at_s: float,
                 with_psd: bool) -> tuple[dict, dict | None]:
    """One task: cfg's record on one scene, and its error spectrum if `with_psd`."""
    run = scene_run(ms, duration_s)
    if cfg not in _WARMED:  # compiled before anything is timed
        warm_up(cfg, run)
        _WARMED.add(cfg)
    record, est = motion_record(cfg, run, scene_reference(ms, duration_s), latency(cfg, scene_step_test(ms, at_s)))
    return record, psd_entry(run, cfg, est) if with_psd else None


def scene_truth_psd(ms: MotionScene, duration_s: float | None) -> dict:
    """One task: the truth's spectrum on one scene."""
    return truth_psd(scene_run(ms, duration_s))


@dataclass
class MotionResults:
    """The real-motion part of results.json."""

    records: list[dict]
    psd: dict
    """scene -> {"truth": {...}, label: {"f_hz", "psd" (3 axes)}}."""
    trade: list[dict]
    skipped: list[str]

    def as_dict(self) -> dict:
        return {"records": self.records, "psd": self.psd, "disc_rate_trade": self.trade, "skipped": self.skipped}


def run_motion(configs: list[Config], quick: bool, *, trade: bool = True, progress: bool = True,
               where: Where = Where()) -> MotionResults:
    """Every configuration on every real-motion scene that can run here (and the trade), each
    configuration on each scene (and each disc rate of the trade) a task run where `where` says."""
    scenes, skipped = scenes_here()
    defaults = set(default_configs())
    duration_s = QUICK_DURATION_S if quick else None
    runs = [Task(f"{cfg.label} on {ms.name}", scene_config,
                 (ms, cfg, duration_s, STEP_TEST_AT_S, ms.name in PSD_SCENES and cfg in defaults))
            for ms in scenes for cfg in configs]
    truths = [Task(f"truth spectrum of {ms.name}", scene_truth_psd, (ms, duration_s))
              for ms in scenes if ms.name in PSD_SCENES]
    rates = [Task(f"disc-rate trade at {w:g} rad/s", trade_records, (w, TRADE_DURATION_S[quick], disc_configs()))
             for w in (DISC_RATES_RAD_S if trade else ())]
    tasks = runs + truths + rates
    with connect(where, n_tasks=len(tasks), what="the real-motion benchmark") as pool:
        out = values(run_tasks(pool, tasks, progress=progress, desc="real motion", unit="run"))
    n_runs, n_truths = len(runs), len(truths)
    results, truth_out, trade_out = out[:n_runs], out[n_runs:n_runs + n_truths], out[n_runs + n_truths:]
    psd = {task.args[0].name: {"truth": value} for task, value in zip(truths, truth_out)}
    for (record, entry), task in zip(results, runs):
        if entry is not None:
            psd[record["scene"]][task.args[1].label] = entry
    return MotionResults([record for record, _ in results], psd, [r for rs in trade_out for r in rs], skipped)
