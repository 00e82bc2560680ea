"""The soak at test-suite length: 30 s of full-rate recording (three discs at 4000 samples/s, in
real time over a pty) by `scripts/soak`: zero loss (samples in the file == rows the emulator
sent, no gap, no overrun) and the acquiring process's resident memory growing by less than
10 MB after a 10 s warm-up. `scripts/soak --minutes 10` is the long run."""
from __future__ import annotations

import json
import subprocess

import pytest

from fault_support import Outcome, report
from mock_support import REPO

pytestmark = pytest.mark.timeout(180)
MINUTES = 0.5
WARMUP_S = 10.0


def test_thirty_seconds_at_full_rate_lose_nothing_and_do_not_grow(tmp_path):
    out = tmp_path / "soak.json"
    run = subprocess.run([str(REPO / "scripts" / "soak"), "--minutes", str(MINUTES), "--warmup-s", str(WARMUP_S),
                          "--json", str(out)], cwd=REPO, capture_output=True, text=True, timeout=170)
    r = json.loads(out.read_text())
    assert run.returncode == 0, run.stdout + run.stderr
    assert r["pass"] and r["zero_loss"] and r["outcome"] == "completed" and r["complete"]
    assert r["samples_in_file"] == r["rows_sent"] >= MINUTES * 60 * 4000
    assert r["gaps"] == r["rows_overrun"] == r["decoder_errors"] == 0
    assert r["rss_samples"] >= 2 * 5 + WARMUP_S and r["rss_growth_mb"] < r["rss_limit_mb"] == 10.0
    assert r["machine"] in run.stdout
    report(Outcome(
        fault=f"load: full rate in real time, {MINUTES * 60:g} s (scripts/soak)", link="serial (pty, real time)",
        order=70, injected="3 discs at 4000 samples/s", detected=f"{r['gaps']} gaps, {r['rows_overrun']} overrun",
        samples_sent=r["rows_sent"], samples_stored=r["samples_in_file"],
        samples_lost=r["rows_sent"] - r["samples_in_file"],
        recovery=f"resident memory of rig acquire {r['rss_after_warmup_mb']:.1f} MB after a {WARMUP_S:g} s warm-up "
                 f"from the recording's start, "
                 f"{r['rss_growth_mb']:+.2f} MB by the end (limit 10 MB)",
        extra={"wall_s": r["wall_s"]}))
