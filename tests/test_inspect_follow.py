"""`rig inspect --follow` follows for as long as the writer holds the log's lock (a stall longer
than --idle-timeout does not end it; the writer's end does, killed or closed), follows the
replacement an --overwrite writer is writing, and rejects --interval and --idle-timeout values
that are not finite or are negative."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest

from daq.commands.sim import simulate_to_log
from log_support import GUARD_S, REPO, WriterProcess, one_error_line, rig
from mock_hw.model import load_scene
from mock_support import scene_table, write_scene

pytestmark = pytest.mark.timeout(180)
IDLE_S = 0.2
STALL_S = 1.5
"""A writer stall several times the idle timeout (a stall is what is tested, not a wait for something)."""


class Follower:
    """`rig inspect LOG --follow` as a subprocess; `wait_for_samples(n)` reads its progress until it
    shows n samples."""

    def __init__(self, path, *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "daq.cli", "inspect", str(path), "--follow", *args],
                                     cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.seen = b""

    def wait_for_samples(self, n: int) -> None:
        while f"\rsamples {n} ".encode() not in self.seen:
            chunk = os.read(self.proc.stdout.fileno(), 4096)
            assert chunk, f"the follower ended: {self.seen.decode()} {self.proc.stderr.read().decode()}"
            self.seen += chunk

    def finish(self) -> tuple[int, str, str]:
        rest, err = self.proc.communicate(timeout=GUARD_S)
        return self.proc.returncode, (self.seen + rest).decode(), err.decode()

    def __enter__(self) -> "Follower":
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def test_follow_lasts_as_long_as_the_writer_holds_its_lock(tmp_path):
    path = tmp_path / "run.h5"
    with WriterProcess(path) as w:
        w.rows(800)
        with Follower(path, "--interval", "0.05", "--idle-timeout", str(IDLE_S)) as f:
            f.wait_for_samples(800)
            time.sleep(STALL_S)  # the writer stalls (a lost link being reconnected, say)
            w.rows(400)
            f.wait_for_samples(1200)  # the follower is still there
            w.close()
            rc, out, err = f.finish()
    assert rc == 0, err
    assert re.search(r"^samples\s+1200\s", out, re.M) and "complete" in out and "INCOMPLETE" not in out


def test_follow_ends_when_the_writer_is_killed_however_long_the_idle_timeout(tmp_path):
    path = tmp_path / "run.h5"
    with WriterProcess(path) as w:
        w.rows(800)
        with Follower(path, "--interval", "0.05", "--idle-timeout", "3600") as f:
            f.wait_for_samples(800)
            w.kill()
            rc, out, err = f.finish()
    assert rc == 0, err
    assert "its writer was killed" in out and f"rig recover {path}" in out


def test_follow_of_a_log_being_replaced_follows_the_replacement(tmp_path):
    path = tmp_path / "run.h5"
    simulate_to_log(load_scene(write_scene(tmp_path / "s.toml", scene_table(duration_s=0.5))), path, progress=False)
    with WriterProcess(path, overwrite=True) as w:
        w.rows(800)
        with Follower(path, "--interval", "0.05", "--idle-timeout", str(IDLE_S)) as f:
            f.wait_for_samples(800)
            w.rows(400)
            f.wait_for_samples(1200)
            w.close()
            rc, out, err = f.finish()
    assert rc == 0, err
    assert f"following {w.write_path.name}, written by process {w.pid} to replace {path}" in err
    assert re.search(r"^source\s+acquire\s.*\scomplete$", out, re.M) and re.search(r"^samples\s+1200\s", out, re.M)


@pytest.mark.parametrize("option, value", [("--interval", v) for v in ("nan", "inf", "-1", "0", "-inf", "x")]
                         + [("--idle-timeout", v) for v in ("nan", "inf", "-0.5", "-inf")])
def test_follow_rejects_timing_options_that_are_not_finite_or_are_negative(tmp_path, option, value):
    path = tmp_path / "run.h5"
    simulate_to_log(load_scene(write_scene(tmp_path / "s.toml", scene_table(duration_s=0.2))), path, progress=False)
    r = rig("inspect", str(path), "--follow", f"{option}={value}", timeout_s=60)
    assert r.returncode == 2 and r.stdout == ""
    one_error_line(r, "inspect", option, "finite number of seconds")
