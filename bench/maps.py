"""`scripts/stability_maps`: run the stability sweeps, write the charts and docs/stability.md."""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from cluster import add_arguments as add_cluster_arguments, where_from_args
from rigcore.errors import UserError

from .conditions import conditions
from .machine import machine_info, machine_line
from .report import stability_markdown
from .stability import boundaries, run_sweeps, to_json
from .stability_charts import write_condition_chart

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/stability_maps", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer values, 4 s scenes (a smoke run)")
    ap.add_argument("--duration", type=float, metavar="S", help="scene length per point (default 12 s, quick 4 s)")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "stability.md", help="the document to write")
    ap.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures", help="folder of the charts")
    ap.add_argument("--json", type=Path, metavar="FILE", help="also write every point as JSON")
    ap.add_argument("--only", action="append", metavar="CONDITION",
                    choices=[c.name for c in conditions()], help="run only this condition (repeatable)")
    add_cluster_arguments(ap, "values of the conditions")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    duration_s = args.duration or (4.0 if args.quick else 12.0)
    try:
        points, delays = run_sweeps(args.quick, duration_s=duration_s, only=args.only, progress=not args.quiet,
                                    where=where_from_args(args))
    except UserError as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    bounds = boundaries(points, args.quick)
    machine = machine_line(machine_info())
    args.figures.mkdir(parents=True, exist_ok=True)
    args.doc.parent.mkdir(parents=True, exist_ok=True)
    charts = {}
    for cond in conditions(args.quick):
        pts = [p for p in points if p.condition == cond.name]
        if pts:
            charts[cond.name] = write_condition_chart(cond, pts, [b for b in bounds if b.condition == cond.name],
                                                      args.figures / f"stability-{cond.name}.png", machine)
    words = ["scripts/stability_maps"] + (["--quick"] if args.quick else []) + (
        ["--duration", f"{args.duration:g}"] if args.duration else [])
    command = " ".join(shlex.quote(w) for w in words)
    args.doc.write_text(stability_markdown(points, bounds, delays, charts, args.doc, command, machine, duration_s,
                                           args.quick), encoding="utf-8")
    if args.json:
        args.json.write_text(json.dumps(to_json(points), indent=1) + "\n", encoding="utf-8")
    for path in [args.doc, *charts.values()]:
        print(f"{path}: written")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
