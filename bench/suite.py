"""What `rig bench -o DIR` writes: the standard scenes and the real-motion benchmark, in
results.json, summary.md and the charts."""
from __future__ import annotations

from pathlib import Path

from cluster import Where

from . import benchmark
from .charts import write_charts, write_motion_charts
from .machine import machine_line
from .motion_charts import write_psd_chart, write_trade_chart
from .realmotion import TRADE_SCENE, MotionResults, run_motion
from .summary import summary_markdown


def motion_charts(motion: MotionResults, machine: str, figures: Path, psd_name: str = "bench-error-psd.png",
                  pareto: bool = True) -> list[Path]:
    """The real-motion charts that have data: the in-band Pareto charts, the error spectra, the trade."""
    out = write_motion_charts(motion.records, machine, figures) if pareto and motion.records else []
    if motion.psd:
        edges = {r["scene"]: r["band_edge_hz"] for r in motion.records}
        out.append(write_psd_chart(motion.psd, edges, machine, figures / psd_name))
    if motion.trade:
        out.append(write_trade_chart(motion.trade, TRADE_SCENE, machine, figures / "bench-disc-rate.png"))
    return out


def write_bench(out: Path, figures: Path, quick: bool, command: str, progress: bool = True,
                where: Where = Where()) -> tuple[list[Path], list[str]]:
    """Run everything, the tasks where `where` says; (the files written, a message for each
    real-motion scene skipped)."""
    records = benchmark.run_bench(quick, progress=progress, where=where)
    motion = run_motion(benchmark.plan(quick).configs, quick, progress=progress, where=where)
    results = out / "results.json"
    benchmark.write_results({"standard": records, "real_motion": motion.as_dict()}, results)
    machine = machine_line(records[0]["machine"])
    charts = write_charts(records, figures)
    extra = motion_charts(motion, machine, figures)
    summary = out / "summary.md"
    summary.write_text(summary_markdown(records, command, charts, summary, motion, extra), encoding="utf-8")
    return [results, summary, *charts, *extra], motion.skipped
