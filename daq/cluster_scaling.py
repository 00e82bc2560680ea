"""`scripts/bench_cluster`: `rig reprocess` throughput in logs per second against the number of
Dask worker processes on this machine (the `-j N` path: a LocalCluster of one-thread workers,
the code path of a cluster), each against one worker process timed in the same run, and in this
process without Dask. The counts take turns pass by pass, so that a load that changes over
minutes falls on all of them alike; CPU seconds per log (this process and the workers) show what
the distribution itself costs. Prints the machine, its load and a markdown table (docs/cluster.md)."""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import shlex
import statistics
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

import psutil

from bench.machine import machine_info
from cluster import Failed, Pool
from cluster.backend import local_cluster
from daq.cli import main as rig
from daq.commands.reprocess import log_work
from daq.reprocess_tasks import LogJob, run_jobs

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "white-noise-4k.toml"


def _cpu_s(procs: list[psutil.Process]) -> float:
    return sum(sum(p.cpu_times()[:2]) for p in procs)


def _pass(pool: Pool, procs: list[psutil.Process], jobs: list[LogJob], work) -> tuple[float, float]:
    """(wall seconds, CPU seconds of `procs`) of one pass over every log on `pool`."""
    c0, t0 = _cpu_s(procs), time.perf_counter()
    results = run_jobs(pool, jobs, work, overwrite=True, progress=False)
    wall, cpu = time.perf_counter() - t0, _cpu_s(procs) - c0
    failed = [r for r in results if isinstance(r, Failed)]
    if failed:
        raise SystemExit(f"scripts/bench_cluster: {failed[0].name}: {failed[0].message}")
    return wall, cpu


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _make_logs(folder: Path, n: int, duration_s: float) -> list[Path]:
    logs = []
    for seed in range(1, n + 1):
        path = folder / f"run{seed}.h5"
        with contextlib.redirect_stdout(io.StringIO()):
            rig(["sim", str(SCENE), "-o", str(path), "--duration", f"{duration_s:g}", "--seed", str(seed), "--quiet"])
        logs.append(path)
    return logs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench_cluster", description=__doc__)
    ap.add_argument("--logs", type=int, default=8, help="logs per pass (default 8)")
    ap.add_argument("--duration", type=float, default=60.0, metavar="S",
                    help="seconds of white-noise-4k (4000 rows/s) per log (default 60)")
    ap.add_argument("--workers", default="1,2,3,4", metavar="N,N,...", help="worker process counts (default 1,2,3,4)")
    ap.add_argument("--method", action="append", metavar="M", help="estimator, repeatable (default demod)")
    ap.add_argument("--repeats", type=int, default=5, help="timed passes per count, after one untimed (default 5)")
    args = ap.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    methods = args.method or ["demod"]
    info = machine_info()
    print(f"machine: {info['cpu']}, {info['cpu_count']} CPUs, {info['platform']}; python {info['python']}, numpy "
          f"{info['numpy']}, numba {info['numba']}, dask {metadata.version('dask')}, distributed "
          f"{metadata.version('distributed')}; load average {_load()} at the start")
    print("command: " + " ".join(shlex.quote(w) for w in ["scripts/bench_cluster", *(argv or sys.argv[1:])]))
    with tempfile.TemporaryDirectory(prefix="rig-bench-cluster-") as tmp, contextlib.ExitStack() as stack:
        logs = _make_logs(Path(tmp), args.logs, args.duration)
        print(f"work: {args.logs} logs of {args.duration:g} s ({int(args.duration * 4000)} rows of 3 discs each, "
              f"{sum(p.stat().st_size for p in logs) / 1e6:.0f} MB in all), --method {' --method '.join(methods)}; "
              f"best and median of {args.repeats} passes after one untimed pass (imports, compiled kernels)")
        jobs = [LogJob(p, p.with_name(p.stem + ".est.h5")) for p in logs]
        work = log_work(methods, {})
        me = psutil.Process()
        where: dict[str, tuple[Pool, list, float | None]] = {"in this process (no Dask)": (Pool(), [me], None)}
        for n in counts:
            t0 = time.perf_counter()
            pool = stack.enter_context(local_cluster(n, what="scripts/bench_cluster"))
            pids = pool.client.run(os.getpid).values()
            where[f"{n} worker process{'es' if n > 1 else ''}"] = (pool, [me, *map(psutil.Process, pids)],
                                                                   time.perf_counter() - t0)
        passes: dict[str, list] = {label: [] for label in where}
        for r in range(args.repeats + 1):
            for label, (pool, procs, _) in where.items():
                timed = _pass(pool, procs, jobs, work)
                if r:
                    passes[label].append(timed)
    one = min(w for w, _ in passes["1 worker process"]) if 1 in counts else None
    print("\n| where | logs/s (best) | logs/s (median) | x 1 worker process | CPU s per log | cluster start-up s |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, (_, _, start_s) in where.items():
        walls, cpus = [w for w, _ in passes[label]], [c for _, c in passes[label]]
        ratio = f"{one / min(walls):.2f}" if one else "-"
        print(f"| {label} | {args.logs / min(walls):.2f} | {args.logs / statistics.median(walls):.2f} | {ratio} | "
              f"{statistics.median(cpus) / args.logs:.3f} | {'-' if start_s is None else f'{start_s:.1f}'} |")
    print(f"\nload average {_load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
