"""Runs the reliability suite (tests/test_fault_*.py, tests/test_soak.py, tests/test_fuzz_*.py,
tests/test_data_safety.py) with pytest -n 2; every fault scenario writes its numbers (what the
emulator injected, what the session detected, samples sent / stored / lost, time to recover)
and every probe of hostile input its row (the command, its exit status and line, the data
kept) to a folder, and this tool turns them into docs/reliability.md with the command, the
machine and the suite's results. With --soak-minutes M it also runs `scripts/soak --minutes M` and
reports it. Nothing in the document is typed in: every number comes from the run.
Exit status: pytest's (the document is written either way and says what failed)."""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

import h5py
import numpy as np
import psutil

from .machine import git_commit, platform_cpus

ROOT = Path(__file__).resolve().parents[1]
CLOSING_NOTE = [
    "The fuzz tests (`tests/test_fuzz_*.py`, hypothesis, derandomized: the same examples on every machine;",
    "`RIG_FUZZ_EXAMPLES=5000 RIG_FUZZ_RANDOM=1` for a longer random campaign) feed the frame decoder, the",
    "CAN decoder, both scene loaders and the log reader well-framed garbage, damaged streams, mutated",
    "scenes and damaged files: only the documented errors (`ProtocolError` counted inside the decoders,",
    "`SceneError`, `LogFormatError`) may come out, under a pytest-timeout. `tests/test_data_safety.py`:",
    "no pickle/eval/exec/unsafe loaders in the packages or scripts, metadata as JSON in fixed-length",
    "strings, the rig description validated on load, the emulator on loopback unless told, and",
    "`rig acquire --overwrite` leaving the old log intact when killed mid-run.",
]


def suite() -> list[str]:
    """The reliability suite's test files, relative to the repository."""
    files = sorted(str(f.relative_to(ROOT)) for pattern in ("test_fault_*.py", "test_fuzz_*.py")
                   for f in (ROOT / "tests").glob(pattern))
    return files + ["tests/test_soak.py", "tests/test_data_safety.py"]


def machine() -> str:
    return (f"{platform_cpus()}, {psutil.virtual_memory().total / 2**30:.1f} GiB; python {platform.python_version()}, "
            f"numpy {np.__version__}, h5py {h5py.__version__} (HDF5 {h5py.version.hdf5_version})")


def detail(key: str, value) -> str:
    """`wall_s: 1.234` as 'wall 1.23 s', `note: ...` as the note, others as 'key value'."""
    if key == "note":
        return str(value)
    if key.endswith("_s") and isinstance(value, float):
        return f"{key[:-2].replace('_', ' ')} {value:.2f} s"
    return f"{key.replace('_', ' ')} {value}"


def cell(text) -> str:
    return "n/a" if text is None else str(text).replace("|", "\\|").replace("\n", " ")


def per_file_results(junit: Path) -> tuple[dict, list[str]]:
    """Passed / failed / skipped counts and time per test file from pytest's JUnit XML, and the
    failed tests."""
    per_file: dict = defaultdict(lambda: {"passed": 0, "failed": 0, "skipped": 0, "time_s": 0.0})
    failed_tests = []
    if junit.exists():
        for case in ET.parse(junit).getroot().iter("testcase"):
            f = case.get("classname", "").replace(".", "/") + ".py"
            rec = per_file[f]
            rec["time_s"] += float(case.get("time", 0.0))
            if case.find("failure") is not None or case.find("error") is not None:
                rec["failed"] += 1
                failed_tests.append(f"{f}::{case.get('name')}")
            elif case.find("skipped") is not None:
                rec["skipped"] += 1
            else:
                rec["passed"] += 1
    return per_file, failed_tests


def run_soak(minutes: float, tmp: Path) -> dict:
    """`scripts/soak --minutes M`'s numbers, or {"pass": False, "error": ...}."""
    soak_json = tmp / "soak.json"
    run = subprocess.run([str(ROOT / "scripts" / "soak"), "--minutes", str(minutes), "--json",
                          str(soak_json)], cwd=ROOT, capture_output=True, text=True)
    print(run.stdout)
    return json.loads(soak_json.read_text()) if soak_json.exists() else {"pass": False, "error": run.stderr[-500:]}


def soak_section(minutes: float, soak: dict) -> list[str]:
    lines = ["", f"## Soak ({minutes:g} min, `scripts/soak --minutes {minutes:g}`)", ""]
    if "error" in soak:
        return lines + [f"scripts/soak failed: {cell(soak['error'])}"]
    return lines + [
        f"Three discs at 4000 samples/s in real time over a pty, {soak['duration_s']:g} s at speed "
        f"({soak['wall_s']:.0f} s wall), on {soak['machine']}:",
        "",
        f"- samples: {soak['samples_in_file']} in the file, {soak['rows_sent']} sent by the rig, "
        f"{soak['rows_overrun']} overrun, {soak['gaps']} gaps, {soak['decoder_errors']} decoder errors: "
        f"{'zero loss' if soak['zero_loss'] else 'LOSS'};",
        f"- resident memory of `rig acquire`: {soak['rss_after_warmup_mb']:.1f} MB after a {soak['warmup_s']:g} s "
        f"warm-up from the recording's start, {soak['rss_growth_mb']:+.2f} MB by the end "
        f"(limit {soak['rss_limit_mb']:g} MB), peak "
        f"{soak['rss_peak_mb']:.1f} MB ({soak['rss_samples']} samples, one a second);",
        f"- {'PASS' if soak['pass'] else 'FAIL'}.",
    ]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="scripts/reliability_report", description=__doc__)
    p.add_argument("--soak-minutes", type=float, default=0.0, help="also run scripts/soak for this long (default: no)")
    p.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "reliability.md")
    p.add_argument("pytest_args", nargs="*", help="after --: extra pytest arguments")
    args = p.parse_args(argv)
    command = "scripts/reliability_report" + "".join(f" {shlex.quote(a)}" for a in argv)
    files = suite()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        outcomes_dir = tmp / "outcomes"
        outcomes_dir.mkdir()
        junit = tmp / "junit.xml"
        env = {**os.environ, "RIG_RELIABILITY_OUT": str(outcomes_dir), "PYTHONPATH": str(ROOT)}
        started = datetime.datetime.now(datetime.timezone.utc)
        t0 = time.monotonic()
        pytest = subprocess.run([sys.executable, "-m", "pytest", "-n", "2", "-p", "no:cacheprovider", "-q",
                                 f"--junitxml={junit}", *files, *args.pytest_args], cwd=ROOT, env=env,
                                capture_output=True, text=True)
        suite_s = time.monotonic() - t0
        tail = [line for line in pytest.stdout.strip().splitlines() if line.strip()][-1:] or ["(no pytest output)"]
        print(pytest.stdout[-3000:])
        records = [json.loads(f.read_text()) for f in outcomes_dir.glob("*.json")]
        outcomes = sorted((r for r in records if "probe" not in r), key=lambda o: (o["order"], o["link"]))
        probes = sorted((r["probe"] for r in records if "probe" in r), key=lambda o: (o["order"], o["input"]))
        per_file, failed_tests = per_file_results(junit)
        soak = run_soak(args.soak_minutes, tmp) if args.soak_minutes > 0 else None

    lines = [
        "# Reliability under faults, load and bad input",
        "",
        f"Generated by `{command}` on {started:%Y-%m-%d %H:%M} UTC at commit {git_commit(ROOT)}, from a run of the",
        "reliability suite (pytest -n 2): every number below was measured in that run (the emulator's own",
        "count of what it injected, the recorded log's events and rows), none is typed in.",
        "",
        f"Machine: {machine()}.",
        "",
        f"Suite: `{' '.join(files)}`: {tail[0].strip('= ')} ({suite_s:.0f} s wall).",
        "",
        "## Faults through whole sessions",
        "",
        "`rig mock` (the emulator, as fast as possible unless marked real time) injects the fault; `rig acquire`",
        "records; the log is checked row by row against the Simulator's output for the same scene and seed",
        "(device time, accelerometer and encoder to the wire's quantisation; `tests/fault_support.py`). *Sent*",
        "is the emulator's count of rows it handed to the link, *stored* the rows in the log, *lost* the",
        "difference (the driver also takes the rows still in flight after the STOP_STREAM acknowledgement,",
        "which CAN sends ahead of queued rows, docs/acquisition.md).",
        "",
        "| fault | link | injected | detected | sent | stored | lost | recovery |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        lines.append(f"| {cell(o['fault'])} | {cell(o['link'])} | {cell(o['injected'])} | {cell(o['detected'])} | "
                     f"{cell(o['samples_sent'])} | {cell(o['samples_stored'])} | {cell(o['samples_lost'])} | "
                     f"{cell(o['recovery'])} |")
    notes = [(o["fault"], o["link"], o["extra"]) for o in outcomes if o["extra"]]
    if notes:
        lines += ["", "Details of the same runs:", ""]
        for fault, link, extra in notes:
            lines.append(f"- {fault}, {link}: {', '.join(detail(k, v) for k, v in extra.items())}")
    lines += ["", "What each scenario asserts is in its test's docstring (`tests/test_fault_*.py`)."]
    lines += probe_section(probes)
    if soak is not None:
        lines += soak_section(args.soak_minutes, soak)
    lines += ["", "## The suite's files", "", "| file | passed | failed | skipped | time (s) |",
              "|---|---|---|---|---|"]
    for f in sorted(per_file):
        r = per_file[f]
        lines.append(f"| `{f}` | {r['passed']} | {r['failed']} | {r['skipped']} | {r['time_s']:.1f} |")
    if failed_tests:
        lines += ["", "Failed in this run:", ""] + [f"- `{t}`" for t in failed_tests]
    lines += ["", *CLOSING_NOTE, ""]
    args.output.write_text("\n".join(lines))
    print(f"wrote {args.output} ({len(outcomes)} scenarios, {len(probes)} probes)")
    return pytest.returncode


def probe_section(probes: list[dict]) -> list[str]:
    """The probes of hostile input, signals and loss: one row each, as the tests ran them."""
    lines = [
        "",
        "## Probes: hostile input, signals, loss",
        "",
        "Each row is one command run as a user would (`tests/test_fault_input.py`, `tests/test_fault_signals.py`,",
        "`tests/test_fault_link.py`): what was given, its exit status and the line it printed (the last line:",
        "stderr for an error, else stdout), and what became of the data, each checked by the test that ran it.",
        "`rig acquire`'s exit statuses are in docs/acquisition.md, \"Exit statuses\".",
        "",
        "| input | outcome | data kept |",
        "|---|---|---|",
    ]
    return lines + [f"| {cell(o['input'])} | {cell(o['outcome'])} | {cell(o['kept'])} |" for o in probes]


if __name__ == "__main__":
    raise SystemExit(main())
