"""`rig bench`: every configuration on the standard scenes; throughput, latency (group delay and
settling after a 1 m/s^2 step added to the scene's motion) and accuracy (RMS error, ratio to the
Cramer-Rao bound)."""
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
from .scenes import STEP_AT_S, SimRun, StepTest, build_scene, simulate, step_test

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
    step_at_s: float = STEP_AT_S


def plan(quick: bool) -> BenchPlan:
    """The full grid (five timed passes) or the quick one (three, shorter scenes)."""
    scenes = tuple((name, QUICK_DURATION_S[name] if quick else None) for name in BENCH_SCENES)
    return BenchPlan(quick, 3 if quick else 5, bench_configs(quick), scenes)


def sampling_key(run: SimRun) -> str:
    """A run's sampling, which sets the chunk size fed after the step (FINE_ROWS)."""
    return "quarter-turn" if run.scene.rig.quarter_turn else "fixed"


def latency(cfg: Config, test: StepTest) -> tuple[float, float]:
    """(group delay, settling time) of cfg on a step test: both runs fed in small chunks around
    the step, each estimate timed when update() returns it (NaN for a method that returns
    everything at finish())."""
    fine = FINE_ROWS[sampling_key(test.background)]
    schedule = [(test.at_s - 0.05, fine), (test.at_s + 1.5, 32 * fine)]
    t_av, resp = step_response(run_scheduled(cfg, test.background, schedule),
                               run_scheduled(cfg, test.stepped, schedule))
    # the chunk that returned an estimate ended up to fine - 1 rows after it became available
    t_av = t_av - 0.5 * (fine - 1) / (test.background.rig.odr_hz or math.inf)
    return (group_delay_s(t_av, resp, test.duration_s, step_at_s=test.at_s),
            settling_s(t_av, resp, step_at_s=test.at_s))


def record(cfg: Config, run: SimRun, delay_s: float, settle_s: float, repeats: int, machine: dict) -> dict:
    """One results.json record: cfg on one scene, with the latency measured on its step test."""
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


@functools.lru_cache(maxsize=4)
def scene_step_test(name: str, at_s: float) -> StepTest:
    """A bench scene's step test (the scene file's own length cut to the test's), once per process."""
    return step_test(name, build_scene(name), at_s)


@functools.lru_cache(maxsize=1)
def machine(repeats: int) -> dict:
    """This machine and its yardstick, measured once per process (a cluster's records each say
    where their throughput was timed)."""
    return dict(machine_info(), yardstick_rows_per_s=yardstick_rows_per_s(repeats))


def config_records(cfg: Config, p: BenchPlan) -> list[dict]:
    """One task: cfg's records on every scene of the plan, each with its latency on that scene's
    step test."""
    runs = [scene_run(name, duration_s) for name, duration_s in p.scenes]
    measured = machine(p.repeats)
    warm_up(cfg, runs[0])
    return [record(cfg, run, *latency(cfg, scene_step_test(run.name, p.step_at_s)), p.repeats, measured)
            for run in runs]


def run_bench(quick: bool = False, *, progress: bool = True, where: Where = Where()) -> list[dict]:
    """All records of the benchmark (one per configuration and scene, in the plan's order),
    each configuration a task run where `where` says."""
    p = plan(quick)
    tasks = [Task(cfg.label, config_records, (cfg, p)) for cfg in p.configs]
    with connect(where, n_tasks=len(tasks), what="rig bench") as pool:
        outcomes = run_tasks(pool, tasks, progress=progress, desc="rig bench", unit="config")
    return [r for records in values(outcomes) for r in records]


def write_results(results, path: Path) -> None:
    """results.json (NaN written as null)."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v
    path.write_text(json.dumps(clean(results), indent=1) + "\n", encoding="utf-8")
