"""Helpers for the acquisition tests: `rig mock` and `rig acquire` as subprocesses synchronised
on their output, and the checks of a recorded log against the Simulator's rows."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from daq.layout import LogReader
from mock_support import (
    REPO,
    RigMockProcess,
    no_live_estimator,
    reference_rows,
    scene_table,
    wrapped_counts_error,
    write_scene,
)

ODR_HZ = 2000.0
"""Output data rate of the acquisition tests' scene (`scene`)."""
SCENE_RATE = 100.0
"""The scene spins up from rest to this: commanding it keeps the rows those of `rig sim`
whenever the command arrives (real-time runs)."""


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    """The acquisition tests' scene (scene_table at ODR_HZ), once per test module."""
    return write_scene(tmp_path_factory.mktemp("acquire") / "scene.toml", scene_table(odr_hz=ODR_HZ))


STATUS_RE = re.compile(r"^rig acquire: (?P<phase>\S+)\s.*samples (?P<samples>\d+)")


@contextmanager
def rig_mock(scene: Path, tmp_path: Path, link: str = "pty", *extra: str, fast: bool = True):
    """`rig mock` on `link` ('pty', 'tcp', 'slcan'); yields the process (its `url`); killed if
    the test did not stop it."""
    args = {"pty": ["--pty"], "tcp": ["--tcp", "127.0.0.1:0"], "slcan": ["--slcan-pty"]}[link]
    proc = RigMockProcess(scene, [*args, "--fast" if fast else "--realtime", *extra], tmp_path / "mock.json")
    try:
        yield proc
    finally:
        if proc.proc.poll() is None:
            proc.proc.kill()
            proc.proc.wait()


def link_args(link: str, url: str) -> list[str]:
    """The `rig acquire` link options for a mock's URL."""
    if link == "slcan":
        return ["--can", f"slcan:{url}?sleep_after_open=0"]
    return ["--port", url]


class AcquireProcess:
    """`rig acquire --progress` as a subprocess; `wait_for(pred)` reads its status lines until
    one satisfies pred (the synchronisation point), `finish()` waits for its exit."""

    def __init__(self, args: list[str]) -> None:
        env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
        self.proc = subprocess.Popen([sys.executable, "-m", "daq.cli", "acquire", "--progress",
                                      *no_live_estimator(args)], cwd=REPO,
                                     env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []

    def wait_for(self, pred) -> re.Match:
        for line in self.proc.stderr:
            self.lines.append(line)
            m = STATUS_RE.match(line)
            if m and pred(m["phase"], int(m["samples"])):
                return m
        raise AssertionError(f"rig acquire ended first: {''.join(self.lines[-5:])}")

    def wait_for_line(self, pattern: str) -> re.Match:
        """Reads stderr until a line matches `pattern` (re.search): a message such as
        'reconnected after 0.3 s'."""
        for line in self.proc.stderr:
            self.lines.append(line)
            if m := re.search(pattern, line):
                return m
        raise AssertionError(f"rig acquire ended before {pattern!r}: {''.join(self.lines[-5:])}")

    def finish(self, timeout_s: float = 30.0) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out, "".join(self.lines) + err

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def assert_rows_match_simulator(log: LogReader, scene: Path, disc_rates_rad_s, *, by: str = "seq",
                                counts: float = 0.5) -> int:
    """Every row is the Simulator's row of the same model index (same scene and seed, rates
    commanded at model time 0), to `counts` of the wire's quantisation; returns the number of
    rows checked. `by="seq"`: the index is the sequence number (rows of the first segment);
    `by="time"`: the index follows from the device time (every row; the rig did not reboot).
    A real-time run commands its rates at some model time: re-commanding the scene's own rate
    perturbs the model by ~1e-12, which can move a value across a rounding step (`counts=1`)."""
    n = log.n_samples
    t = log.column("samples/t", 0, n)
    if by == "seq":
        mine = log.segments() == 0
        idx = log.column("samples/seq", 0, n)[mine]
    else:
        mine = np.ones(n, dtype=bool)
        idx = np.rint(t * log.rig_info.odr_hz).astype(np.int64)
    ref, info = reference_rows(scene, int(idx.max()) + 1 if len(idx) else 0, disc_rates_rad_s)
    t, accel, angle = t[mine], log.column("samples/accel", 0, n)[mine], log.column("samples/angle", 0, n)[mine]
    lsb = info.accel_lsb_m_s2
    assert np.max(np.abs(t - ref.t_s[idx])) <= 0.5e-6
    da = np.abs(accel - ref.accel_m_s2[idx])
    worst = np.unravel_index(np.argmax(da), da.shape)
    assert da[worst] <= counts * lsb * (1 + 1e-9), f"row {worst[0]} (seq {idx[worst[0]]}) off by {da[worst]:.3g} m/s^2"
    assert np.max(wrapped_counts_error(angle, ref.angle_rad[idx], info.encoder_cpr)) <= counts + 1e-6
    assert np.ptp(ref.accel_m_s2[idx, 2]) > 1e3 * lsb  # the rows differ: the comparison has teeth
    return int(mine.sum())


def raw_counts_exact(log: LogReader) -> bool:
    """accel is exactly an integer count times the rig's scale factor."""
    lsb = log.rig_info.accel_lsb_m_s2
    accel = log.column("samples/accel", 0, log.n_samples)
    return bool(np.array_equal(np.rint(accel / lsb) * lsb, accel))


def kinds(log: LogReader) -> list[str]:
    return [e["kind"] for e in log.events()]
