"""Soak: a long full-rate session in real time, `rig mock --realtime --pty` and `rig acquire` as
subprocesses (three discs at 4000 samples/s, scenes/white-noise-4k.toml unless --scene), then:
  - loss: samples in the file against the rows the emulator sent (must be equal: no gap, no
    overrun, no decoder error);
  - memory: resident set of the acquiring process, sampled every second (psutil); its growth
    from the end of the warm-up (counted from the log's creation, after the process's start-up:
    imports, the estimators' compilation, the rig's handshake, which a loaded machine slows) to
    the end (median of the first and last five samples) must stay under --rss-limit-mb (10 MB).
Prints the machine, the numbers and PASS/FAIL; exit status 0 on PASS. --json writes the numbers."""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import psutil

from daq.layout import LogReader

from .args import positive_float
from .machine import platform_cpus

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_PERIOD_S = 1.0
WINDOW = 5


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="scripts/soak", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=positive_float, default=10.0, help="recorded time at speed (default 10)")
    p.add_argument("--warmup-s", type=float, help="memory growth is counted from here (default: a fifth of the "
                                                  "run, at most 60 s)")
    p.add_argument("--scene", type=Path, default=ROOT / "scenes" / "white-noise-4k.toml")
    p.add_argument("--rss-limit-mb", type=float, default=10.0)
    p.add_argument("--json", type=Path, help="also write the numbers here")
    return p.parse_args(argv)


def record(scene: Path, rate: float, duration_s: float, tmp: Path) -> dict:
    """`rig mock` and `rig acquire` for duration_s, the acquiring process's resident set sampled
    every SAMPLE_PERIOD_S (and when the log appeared: the recording's start); what the log holds
    and what the emulator says it sent."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    log_path, fault_log = tmp / "soak.h5", tmp / "mock.json"
    mock = subprocess.Popen([sys.executable, "-m", "daq.cli", "mock", "--scene", str(scene), "--pty",
                             "--realtime", "--fault-log", str(fault_log)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = mock.stdout.readline().strip()
        if not url:
            sys.exit(f"rig mock did not start: {mock.communicate()[1]}")
        acq = subprocess.Popen([sys.executable, "-m", "daq.cli", "acquire", "--port", url, "--speed", f"{rate:g}",
                                "--duration", f"{duration_s:g}", "-o", str(log_path), "--quiet"], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        proc = psutil.Process(acq.pid)
        t0 = time.monotonic()
        rss: list[tuple[float, int]] = []
        started_s = None
        while acq.poll() is None:
            if started_s is None and log_path.exists():
                started_s = time.monotonic() - t0
            try:
                rss.append((time.monotonic() - t0, proc.memory_info().rss))
            except psutil.NoSuchProcess:
                break
            try:
                acq.wait(timeout=SAMPLE_PERIOD_S)  # the sampling period
            except subprocess.TimeoutExpired:
                pass
        wall_s = time.monotonic() - t0
        _, err = acq.communicate()
    finally:
        mock.send_signal(signal.SIGTERM)
        mock.communicate(timeout=60)
    summary = json.loads(fault_log.read_text())
    with LogReader(log_path) as log:
        n = log.n_samples
        seq = log.column("samples/seq", 0, n)
        kinds = [e["kind"] for e in log.events()]
        stop = log.events()[-1] if kinds else {}
        complete = log.complete
    return {"rss": rss, "started_s": started_s or 0.0, "wall_s": wall_s, "returncode": acq.returncode, "stderr": err,
            "summary": summary, "n": n,
            "seq": seq, "kinds": kinds, "stop": stop, "complete": complete, "file_mb": log_path.stat().st_size / 1e6}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    duration_s = args.minutes * 60.0
    warmup_s = args.warmup_s if args.warmup_s is not None else min(duration_s / 5, 60.0)
    try:
        rig = tomllib.loads(args.scene.read_text()).get("rig", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        sys.exit(f"scripts/soak: --scene {args.scene}: {exc}")
    rate = float(rig.get("disc_rate_rad_s", 100.0))
    machine = (f"{platform_cpus()}, {psutil.virtual_memory().total / 2**30:.1f} GiB, "
               f"python {platform.python_version()}")
    print(f"machine: {machine}")
    print(f"soak: {args.scene.name} in real time over a pty, {duration_s:g} s at speed, warm-up {warmup_s:g} s")
    with tempfile.TemporaryDirectory() as tmp:
        r = record(args.scene, rate, duration_s, Path(tmp))
    rss, summary, n, seq, kinds = r["rss"], r["summary"], r["n"], r["seq"], r["kinds"]

    after = [v for t, v in rss if t >= r["started_s"] + warmup_s]
    growth_mb = ((statistics.median(after[-WINDOW:]) - statistics.median(after[:WINDOW])) / 1e6
                 if len(after) >= 2 * WINDOW else float("nan"))
    peak_mb = max(v for _, v in rss) / 1e6 if rss else float("nan")
    consecutive = bool(n) and bool((seq[1:] - seq[:-1] == 1).all())  # real time: from the seq at the stream's start
    result = {
        "machine": machine, "scene": args.scene.name, "duration_s": duration_s, "warmup_s": warmup_s,
        "wall_s": r["wall_s"], "exit_status": r["returncode"], "samples_in_file": n, "rows_sent": summary["rows_sent"],
        "rows_overrun": summary["rows_overrun"], "gaps": kinds.count("gap"),
        "decoder_errors": kinds.count("decoder_error"), "consecutive": consecutive, "complete": r["complete"],
        "outcome": r["stop"].get("outcome"), "file_mb": r["file_mb"],
        "recording_from_s": r["started_s"], "rss_samples": len(rss),
        "rss_after_warmup_mb": statistics.median(after[:WINDOW]) / 1e6 if after else None,
        "rss_growth_mb": growth_mb, "rss_peak_mb": peak_mb, "rss_limit_mb": args.rss_limit_mb,
        "discs_stopped": summary["discs_stopped"],
    }
    zero_loss = (n == summary["rows_sent"] and summary["rows_overrun"] == 0 and result["gaps"] == 0
                 and result["decoder_errors"] == 0 and consecutive)
    result["zero_loss"] = zero_loss
    result["pass"] = bool(zero_loss and r["returncode"] == 0 and r["complete"] and growth_mb < args.rss_limit_mb
                          and summary["discs_stopped"])
    print(f"wall time {r['wall_s']:.1f} s, rig acquire exit {r['returncode']} ({result['outcome']}), "
          f"file {r['file_mb']:.1f} MB")
    print(f"samples: {n} in the file, {summary['rows_sent']} sent by the rig, {summary['rows_overrun']} overrun, "
          f"{result['gaps']} gaps, {result['decoder_errors']} decoder errors: {'zero loss' if zero_loss else 'LOSS'}")
    print(f"memory (resident, rig acquire): {result['rss_after_warmup_mb']:.1f} MB after a {warmup_s:g} s warm-up "
          f"from the recording's start ({r['started_s']:.1f} s after the process's), growth "
          f"{growth_mb:+.2f} MB by the end (limit {args.rss_limit_mb:g} MB), peak {peak_mb:.1f} MB, {len(rss)} samples")
    print("PASS" if result["pass"] else "FAIL")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    if r["returncode"] != 0:
        print(r["stderr"].strip(), file=sys.stderr)
    return 0 if result["pass"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
