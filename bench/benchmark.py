"""`rig bench`: every configuration on the standard scenes; throughput, latency (group delay and
settling after a 1 m/s^2 step) and accuracy (RMS error, ratio to the Cramer-Rao bound)."""
from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from cluster import Task, Where, connect, run_tasks, values

from .configs import Config, bench_configs
from .machine import machine_info
from .metrics import crb_m2_s4, group_delay_s, rms, scored, settling_s, span_s, step_response
from .runner import run_config, run_scheduled, throughput_samples_per_s, warm_up, yardstick_rows_per_s
from .scenes import STEP_AT_S, STEP_DURATION_S, SimRun, build_scene, simulate, step_run

BENCH_SCENES = ("white-noise-4k", "quadcopter", "paper-table1")
QUICK_DURATION_S = {"white-noise-4k": 10.0, "quadcopter": 12.0, "paper-table1": 20.0}
"""--quick: scene lengths (the full run uses each scene file's own duration)."""
FINE_ROWS = {"fixed": 8, "quarter-turn": 1}
"""Chunk size fed after the step: bounds the availability-time error to half a chunk."""


@dataclass(frozen=True)
class BenchPlan:
    """What a benchmark run covers: the configurations, how many timed passes each gets, and
    the scenes (name, length in seconds or None for the scene file's own)."""

    quick: bool
    repeats: int
    configs: list[Config]
    scenes: tuple[tuple[str, float | None], ...] = tuple((name, None) for name in BENCH_SCENES)
    step_duration_s: float = STEP_DURATION_S


def plan(quick: bool) -> BenchPlan:
    """The full grid (five timed passes) or the quick one (three, shorter scenes)."""
    scenes = tuple((name, QUICK_DURATION_S[name] if quick else None) for name in BENCH_SCENES)
    return BenchPlan(quick, 3 if quick else 5, bench_configs(quick), scenes)


def sampling_key(run: SimRun) -> str:
    """Which step scene a run's latency comes from: the one with the same sampling."""
    return "quarter-turn" if run.scene.rig.quarter_turn else "fixed"


def latency(cfg: Config, step: SimRun) -> tuple[float, float]:
    """(group delay, settling time) of cfg on a step scene."""
    fine = FINE_ROWS[sampling_key(step)]
    out = run_scheduled(cfg, step, [(STEP_AT_S - 0.05, fine), (STEP_AT_S + 1.5, 32 * fine)])
    t_av, resp = step_response(out, step)
    # the chunk that returned an estimate ended up to fine - 1 rows after it became available
    t_av = t_av - 0.5 * (fine - 1) / (step.rig.odr_hz or math.inf)
    return group_delay_s(t_av, resp, step.duration_s), settling_s(t_av, resp)


def record(cfg: Config, run: SimRun, delay_s: float, settle_s: float, repeats: int, machine: dict) -> dict:
    """One results.json record: cfg on one scene, with the latency measured on its step scene."""
    out = run_config(cfg, run)
    speed = throughput_samples_per_s(cfg, run, repeats)
    err, valid_fraction = scored(out.estimates, run)
    crb = crb_m2_s4(cfg, run, delay_s)
    total = rms(err)
    return {
        "method": cfg.method,
        "params": cfg.param_dict,
        "label": cfg.label,
        "scene": run.name,
        "sampling": "quarter-turn" if run.scene.rig.quarter_turn else f"{run.rig.odr_hz:g}/s",
        "duration_s": run.duration_s,
        "n_samples": len(run.samples),
        "samples_per_s": speed,
        "speed_vs_yardstick": speed / machine["yardstick_rows_per_s"],
        "latency_s": delay_s,
        "settling_s": settle_s,
        "rms_error_m_s2": total,
        "rms_error_axes_m_s2": [float(v) for v in rms(err, axis=0)],
        "crb_m2_s4": crb,
        "crb_rms_m_s2": math.sqrt(crb) if crb == crb else math.nan,
        "crb_ratio": total * total / crb if crb > 0 else math.nan,
        "span_s": span_s(cfg, run, delay_s),
        "valid_fraction": valid_fraction,
        "n_estimates": int(len(out.estimates)),
        "machine": machine,
    }


@functools.lru_cache(maxsize=4)
def scene_run(name: str, duration_s: float | None) -> SimRun:
    """A bench scene simulated whole, once per process (the same in every process: seeded)."""
    return simulate(name, build_scene(name, {"duration_s": duration_s} if duration_s is not None else None))


@functools.lru_cache(maxsize=2)
def step_runs(duration_s: float) -> dict[str, SimRun]:
    """The step scenes of both samplings, once per process."""
    return {"fixed": step_run(4000.0, duration_s), "quarter-turn": step_run("quarter-turn", duration_s)}


@functools.lru_cache(maxsize=1)
def machine(repeats: int) -> dict:
    """This machine and its yardstick, measured once per process (a cluster's records each say
    where their throughput was timed)."""
    return dict(machine_info(), yardstick_rows_per_s=yardstick_rows_per_s(repeats))


def config_records(cfg: Config, p: BenchPlan) -> list[dict]:
    """One task: cfg's records on every scene of the plan, its latency from the step scenes."""
    runs = [scene_run(name, duration_s) for name, duration_s in p.scenes]
    measured = machine(p.repeats)
    warm_up(cfg, runs[0])
    lat = {key: latency(cfg, step) for key, step in step_runs(p.step_duration_s).items()}
    return [record(cfg, run, *lat[sampling_key(run)], p.repeats, measured) for run in runs]


def run_bench(quick: bool = False, *, progress: bool = True, where: Where = Where()) -> list[dict]:
    """All records of the benchmark (one per configuration and scene, in the plan's order),
    each configuration a task run where `where` says."""
    p = plan(quick)
    tasks = [Task(cfg.label, config_records, (cfg, p)) for cfg in p.configs]
    with connect(where, n_tasks=len(tasks), what="rig bench") as pool:
        outcomes = run_tasks(pool, tasks, progress=progress, desc="rig bench", unit="config")
    return [r for records in values(outcomes) for r in records]


def write_results(records: list[dict], path: Path) -> None:
    """results.json: the list of records (NaN written as null)."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v
    path.write_text(json.dumps([clean(r) for r in records], indent=1) + "\n", encoding="utf-8")
