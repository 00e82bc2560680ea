"""The fault-injection suite's harness (tests/test_fault_*.py, and scripts/reliability_report
through them): a scene, `rig mock` with injected faults and `rig acquire` as subprocesses (or
the emulator on a python-can virtual channel and the session in process, for CAN), every
recorded row checked against the Simulator, and each scenario's numbers kept for
docs/reliability.md."""
from __future__ import annotations

import contextlib
import io
import json
import os
import re
import selectors
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pytest

from daq.cli import main
from daq.layout import LogReader
from daq.session.runner import EXIT_LOSS
from mock_hw.emulator import EmulatorConfig
from mock_hw.faults import FaultConfig
from mock_hw.model import Simulator, load_scene
from mock_hw.serve import virtual_rig
from mock_support import REPO, RigMockProcess, no_live_estimator, scene_table, wrapped_counts_error, write_scene

RATE_RAD_S = 100.0
"""The scene's discs spin at this rate from power-up and the sessions command it: at speed
from the first row, and the commands leave the Simulator's output as it is."""
REPORT_ENV = "RIG_RELIABILITY_OUT"
"""A folder: each scenario writes its numbers there as JSON (scripts/reliability_report)."""
GUARD_S = 120.0
"""Longest a session may take before the harness gives up (a hang guard, not a measurement)."""


def fault_scene(path: Path, odr_hz: float) -> Path:
    """A moving, noisy scene whose discs are at speed from the first row."""
    table = scene_table(odr_hz=odr_hz, duration_s=600.0, start_from_rest=False)
    return write_scene(path, table)


SERIAL_ODR_HZ = 4000.0
"""Output data rate of the serial fault scenes."""
CAN_ODR_HZ = 1000.0
"""Output data rate of the CAN fault scenes: the highest rate the bus carries (docs/protocol.md, bus load)."""


@pytest.fixture(scope="module")
def serial_scene(tmp_path_factory) -> Path:
    """The serial fault scene, once per test module that imports this fixture."""
    return fault_scene(tmp_path_factory.mktemp("faults") / "serial.toml", SERIAL_ODR_HZ)


@pytest.fixture(scope="module")
def can_scene(tmp_path_factory) -> Path:
    """The CAN fault scene, once per test module that imports this fixture."""
    return fault_scene(tmp_path_factory.mktemp("faults") / "can.toml", CAN_ODR_HZ)


@dataclass
class Session:
    """One `rig acquire` run against the emulator."""

    rc: int
    stdout: str
    stderr: str
    summary: dict
    """The emulator's summary (docs/mock.md): injected faults, rows sent, final state, events."""
    log: Path
    wall_s: float


def serial_session(scene: Path, tmp_path: Path, mock_args: list[str], acquire_args: list[str], *,
                   link: str = "pty", fast: bool = True) -> Session:
    """`rig mock` (pty or tcp) and `rig acquire --port` on it, both subprocesses, to the end."""
    link_args = {"pty": ["--pty"], "tcp": ["--tcp", "127.0.0.1:0"]}[link]
    mock = RigMockProcess(scene, [*link_args, "--fast" if fast else "--realtime", *mock_args],
                          tmp_path / "mock.json")
    out = tmp_path / "run.h5"
    t0 = time.monotonic()
    try:
        acq = subprocess.run(rig_command("acquire", "--port", mock.url, "--speed", str(RATE_RAD_S), "-o", str(out),
                                         "--quiet", *no_live_estimator(acquire_args)),
                             cwd=REPO, env=rig_env(), capture_output=True, text=True, timeout=GUARD_S)
        wall = time.monotonic() - t0
        _, summary, _ = mock.stop()
    finally:
        if mock.proc.poll() is None:
            mock.proc.kill()
            mock.proc.wait()
    return Session(acq.returncode, acq.stdout, acq.stderr, summary, out, wall)


def can_session(scene: Path, tmp_path: Path, faults: FaultConfig, acquire_args: list[str], channel: str,
                fd: bool = False) -> Session:
    """The emulator on python-can virtual channel `channel` (rows in CAN FD frames with `fd`) and
    the session in this process."""
    out = tmp_path / "run.h5"
    emu = virtual_rig(load_scene(scene), channel, EmulatorConfig(realtime=False, faults=faults), unbounded=True,
                      fd=fd)
    stdout, stderr = io.StringIO(), io.StringIO()
    emu.start()
    t0 = time.monotonic()
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            rc = main(["acquire", "--can", f"virtual:{channel}{'?fd=true' if fd else ''}", "--speed", str(RATE_RAD_S),
                       "-o", str(out),
                       "--quiet", *no_live_estimator(acquire_args)])
        wall = time.monotonic() - t0
    finally:
        emu.stop()
    return Session(rc, stdout.getvalue(), stderr.getvalue(), emu.emulator.summary(), out, wall)


def rig_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "daq.cli", *args]


def rig_env() -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}


class ResettingProxy:
    """A TCP relay between a host and `rig mock --tcp` that resets the host's connection (RST:
    SO_LINGER 0) once it has relayed `reset_after_bytes` from the rig, the first time only; later
    connections are relayed untouched. `url` is what the host opens."""

    def __init__(self, rig_port: int, reset_after_bytes: int) -> None:
        self._rig_port = rig_port
        self.reset_after_bytes = reset_after_bytes
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self._listener.getsockname()[1]}"
        self.resets = 0
        self.reset_wall_s: float | None = None
        self.connections = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="resetting-proxy", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self._listener.settimeout(0.05)
        while not self._stop.is_set():
            try:
                host, _ = self._listener.accept()
            except TimeoutError:
                continue
            self.connections += 1
            rig = socket.create_connection(("127.0.0.1", self._rig_port))
            self._relay(host, rig, reset=self.resets == 0)

    def _relay(self, host: socket.socket, rig: socket.socket, reset: bool) -> None:
        sel = selectors.DefaultSelector()
        sel.register(host, selectors.EVENT_READ, rig)
        sel.register(rig, selectors.EVENT_READ, host)
        from_rig = 0
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(0.05):
                    data = key.fileobj.recv(65536)
                    if not data:
                        return
                    key.data.sendall(data)
                    if key.fileobj is rig:
                        from_rig += len(data)
                if reset and from_rig >= self.reset_after_bytes:
                    host.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    self.resets += 1
                    self.reset_wall_s = time.time()
                    return
        except OSError:
            return
        finally:
            sel.close()
            host.close()
            rig.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._listener.close()


def free_tcp_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as s:
        return s.getsockname()[1]


# --- the log against the truth --------------------------------------------------------------
def boot_of(scene: Path, reboot_at_s: float) -> tuple[int, float]:
    """(model index of the first row of the boot, model time it began) for a reboot injected at
    `reboot_at_s`: the first row at or after it (docs/mock.md)."""
    sim = Simulator(load_scene(scene), unbounded=True)
    t = sim.next_until(reboot_at_s + 1.0).samples.t_s
    return int(np.searchsorted(t, reboot_at_s)), reboot_at_s


def check_rows(log: LogReader, scene: Path, boots: dict[int, tuple[int, float]] | None = None,
               can: bool = False, counts: float = 0.5, segments: set[int] | None = None) -> int:
    """Every stored row is the Simulator's row for its sequence number (same scene and seed),
    after the wire's quantisation: device time to 0.5 us, accel and angle to `counts` (half a
    count: exact). `boots` maps a segment to the boot it belongs to (first model index and model
    time, see `boot_of`); segments not given continue the first boot. `segments`: check only
    those. Returns the rows checked.

    After a reconnection to the same boot use `counts=1`: the rig stopped the discs when the
    host was lost and the new host commanded them again at the same model time, which perturbs
    the model by ~1e-12 and can move a reading across a rounding step."""
    boots = boots or {}
    n = log.n_samples
    seg = log.segments()
    mine = np.isin(seg, list(segments)) if segments is not None else np.ones(n, dtype=bool)
    seq = log.column("samples/seq", 0, n)[mine]
    t = log.column("samples/t", 0, n)[mine]
    index, t0 = np.array(seq), np.zeros(len(seq))
    for s, (first, at_s) in boots.items():
        index[seg[mine] == s] += first
        t0[seg[mine] == s] = at_s
    sim = Simulator(load_scene(scene), unbounded=True)
    ref = sim.next_block(int(index.max()) + 1).samples
    info = sim.rig_info()
    lsb = info.accel_lsb_m_s2
    assert np.max(np.abs(t - (ref.t_s[index] - t0))) <= 0.5e-6 * (1 + 1e-9) + 1e-9
    assert np.max(np.abs(log.column("samples/accel", 0, n)[mine] - ref.accel_m_s2[index])) <= counts * lsb * (1 + 1e-9)
    angle_err = wrapped_counts_error(log.column("samples/angle", 0, n)[mine], ref.angle_rad[index], info.encoder_cpr)
    assert np.max(angle_err) <= counts + 1e-6
    if not can:  # CAN carries rates in 0.01 rad/s, held per disc: compared elsewhere
        assert np.max(np.abs(log.column("samples/disc_rate", 0, n)[mine] - ref.disc_rate_rad_s[index])) <= 1e-4
    assert np.ptp(ref.accel_m_s2[index, 2]) > 1e3 * lsb  # the rows differ: the check has teeth
    return int(mine.sum())


def lost_and_said_so(s: Session, *words: str) -> str:
    """The session lost rows, so it exits EXIT_LOSS (more than the default --max-loss 0) and its
    last line says what was lost, with `words` (the evidence); returns that line."""
    assert s.rc == EXIT_LOSS, s.stderr
    last = s.stdout.strip().splitlines()[-1]
    assert last.startswith(f"{s.log}: LOSS: "), s.stdout
    for w in words:
        assert w in last, last
    return last


def events(log: LogReader, kind: str) -> list[dict]:
    return [e for e in log.events() if e["kind"] == kind]


DECODER_COUNT = re.compile(r"(\w+) \+(\d+)")


def decoder_counts(log: LogReader) -> dict[str, int]:
    """The driver's decoder counters, summed over the `decoder_error` events ('crc_errors +2, ...')."""
    out: dict[str, int] = {}
    for e in events(log, "decoder_error"):
        for name, k in DECODER_COUNT.findall(e["message"]):
            out[name] = out.get(name, 0) + int(k)
    return out


def duplicate_rows(log: LogReader) -> int:
    """Rows the driver dropped as repeats, summed over the `duplicate` events."""
    return sum(int(re.match(r"(\d+) repeated rows", e["message"])[1]) for e in events(log, "duplicate"))


def gap_rows(log: LogReader) -> int:
    return sum(int(e["missing"]) for e in events(log, "gap"))


def max_gap_s(log: LogReader) -> float:
    """Longest stretch of device time without a row inside a segment (0 without gaps)."""
    g = [float(e["t_s"]) - float(e["after_t_s"]) for e in events(log, "gap")]
    return max(g, default=0.0)


# --- what docs/reliability.md reports -------------------------------------------------------
@dataclass
class Outcome:
    """One scenario's numbers, for docs/reliability.md (scripts/reliability_report)."""

    fault: str
    link: str
    injected: str
    """What the emulator injected (its own counters), as text."""
    detected: str
    """What the host recorded about it, as text."""
    samples_sent: int | None
    """None where no one can count them (a rig killed with rows in flight)."""
    samples_stored: int
    samples_lost: int | None
    recovery: str
    """How long until rows came again (or how the session ended), as text with units."""
    order: int = 0
    """Row order in the report."""
    extra: dict = field(default_factory=dict)


def report(outcome: Outcome) -> None:
    """Keep `outcome` for the report when $RIG_RELIABILITY_OUT names a folder (else nothing)."""
    _keep(f"{outcome.order:03d}-{outcome.fault}-{outcome.link}", asdict(outcome))


@dataclass
class Probe:
    """One hostile input tried with the commands alone, for docs/reliability.md's probe table:
    what was given, what came of it (exit status and the line printed), what became of the data.
    Every field is made from the run, not typed in."""

    input: str
    outcome: str
    kept: str
    order: int = 0
    """Row order in the report."""


def report_probe(probe: Probe) -> None:
    """Keep `probe` for the report when $RIG_RELIABILITY_OUT names a folder (else nothing)."""
    _keep(f"probe-{probe.order:03d}-{probe.input[:60]}", {"probe": asdict(probe)})


def _keep(name: str, record: dict) -> None:
    folder = os.environ.get(REPORT_ENV)
    if not folder:
        return
    file_name = re.sub(r"[^\w.-]+", "_", name) + ".json"
    (Path(folder) / file_name).write_text(json.dumps(record, indent=1))
