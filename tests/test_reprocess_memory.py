"""`rig reprocess` streams its input: resident memory does not grow with the input's size."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from daq.cli import main

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "white-noise-4k.toml"


def peak_rss_mb(*args: str) -> float:
    """Peak resident memory of `rig ARGS` run in a child process of its own."""
    # VmHWM is the high-water mark of this program's own memory (getrusage's ru_maxrss would
    # carry over the forking parent's size through exec)
    code = ("import sys; from daq.cli import main; rc = main(sys.argv[1:]); "
            "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]); sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True)
    return int(r.stdout.strip().splitlines()[-1]) / 1024  # kB


def test_memory_does_not_grow_with_the_input(tmp_path):
    sizes_s = (100.0, 500.0)  # 0.4 M and 2 M rows of 3 discs (160 MB of samples in the larger)
    peaks = []
    for duration in sizes_s:
        run = tmp_path / f"run{duration:g}.h5"
        assert main(["sim", str(SCENE), "-o", str(run), "--duration", str(duration), "--quiet"]) == 0
        peaks.append(peak_rss_mb("reprocess", str(run), "--method", "demod", "--method", "quarter-turn",
                                 "-o", str(tmp_path / f"est{duration:g}.h5"), "--quiet"))
        run.unlink()
    small, large = peaks
    assert large < 300, peaks
    assert large - small < 25, f"peak RSS {small:.0f} MB for the small input, {large:.0f} MB for 5x more"
