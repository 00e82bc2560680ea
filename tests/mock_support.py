"""Helpers for the emulator tests: a test scene, raw protocol clients (serial and CAN) that bypass
the drivers, `rig mock` as a subprocess synchronised on its first stdout line, and the emulator
served on any link kind of `wire.links`."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np
import serial
import tomli_w

from mock_hw.emulator import EmulatorConfig
from mock_hw.model import Simulator, load_scene
from mock_hw.serve import EmulatorThread, make_emulator
from wire import CanDecoder, Frame, FrameDecoder, Heartbeat, Message, Samples, State, Status, encode, encode_can
from wire.links import LinkKind

REPO = Path(__file__).resolve().parents[1]
REPLY_TIMEOUT_S = 10.0
"""Guard against a hang only (a test waits for an event, never for a time)."""


def scene_table(odr_hz: float = 500.0, duration_s: float = 12.0, seed: int = 11, **rig) -> dict:
    """A scene with everything that makes samples differ from row to row: spin-up from rest,
    speed ripple, a moving body, bias and noise on every sensor."""
    sensors = {a: {"bias_m_s2": b, "noise_var_m2_s4": 1e-4, "drift_m_s3": 1e-3}
               for a, b in zip("xyz", (0.05, -0.03, 0.02))}
    return {
        "description": "emulator tests",
        "duration_s": duration_s,
        "seed": seed,
        "rig": {"sampling": odr_hz, "disc_rate_rad_s": 100.0, "spin_up_tau_s": 0.2,
                "start_from_rest": True, "max_rate_rad_s": 200.0, **rig},
        "disc": {a: {"ripple_fraction": 0.002, "initial_angle_rad": 0.3 * i} for i, a in enumerate("xyz")},
        "motion": {"kind": "sines", "accel_amp_m_s2": [0.5, 0.3, 0.2], "accel_freq_hz": [1.0, 2.0, 0.5],
                   "omega_amp_rad_s": [0.2, 0.1, 0.3], "omega_freq_hz": [0.5, 1.5, 1.0]},
        "sensor": sensors,
    }


def write_scene(path: Path, table: dict | None = None, faults: dict | None = None) -> Path:
    data = dict(table or scene_table())
    if faults is not None:
        data["faults"] = faults
    path.write_bytes(tomli_w.dumps(data).encode())
    return path


def reference_rows(scene_path: Path, n_rows: int, disc_rates_rad_s=None):
    """Row i of the Simulator's output for the scene (after `set_target_rates(rates)` at model
    time 0 if given; run past the scene's duration as `rig mock` does): what the emulator must
    stream."""
    sim = Simulator(load_scene(scene_path), unbounded=True)
    if disc_rates_rad_s is not None:
        sim.set_target_rates(disc_rates_rad_s)
    return sim.next_block(n_rows).samples, sim.rig_info()


def wrapped_counts_error(angle_rad: np.ndarray, ref_rad: np.ndarray, cpr: int) -> np.ndarray:
    """|angle - ref| in encoder counts, across the 0 / 2 pi wrap."""
    d = np.mod(angle_rad - ref_rad + np.pi, 2 * np.pi) - np.pi
    return np.abs(d) * cpr / (2 * np.pi)


class _Peer:
    """Frames decoded by `_poll` into `_pending`, taken in arrival order by `next`."""

    _pending: list[Frame]

    def _poll(self) -> None:
        raise NotImplementedError

    def next(self, want, timeout_s: float = REPLY_TIMEOUT_S) -> Frame:
        """The next received frame for which want(frame) holds (others are skipped)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            while self._pending:
                f = self._pending.pop(0)
                if want(f):
                    return f
            self._poll()
        raise AssertionError("no such frame from the rig")


class RawSerial(_Peer):
    """The serial protocol by hand (pyserial + the codec), no driver in between."""

    def __init__(self, url: str) -> None:
        self.port = serial.serial_for_url(url, timeout=0.02, exclusive=True)  # as the driver: one host per port
        self.decoder = FrameDecoder()
        self.seq = 0
        self._pending: list[Frame] = []

    def send(self, msg: Message) -> int:
        seq = self.seq
        self.port.write(encode(msg, seq))
        self.seq = (seq + 1) & 0xFFFF
        return seq

    def send_bytes(self, data: bytes) -> None:
        self.port.write(data)

    def _poll(self) -> None:
        try:
            waiting = self.port.in_waiting
        except OSError as exc:  # the ioctl on a pty the rig closed: pyserial does not wrap it
            raise serial.SerialException(f"in_waiting: {exc}") from exc
        self._pending += self.decoder.feed(self.port.read(max(4096, waiting)))

    def close(self) -> None:
        self.port.close()


class RawCan(_Peer):
    """The CAN mapping by hand on a python-can bus (slcan or virtual). Received frames are seen
    two ways: decoded (`next`) and raw (`next_raw`), each in arrival order."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.decoder = CanDecoder(batch_rows=1)
        self.seq = 0
        self._pending: list[Frame] = []
        self._raw: list[can.Message] = []

    def send(self, msg: Message) -> int:
        seq = self.seq
        for cid, data in encode_can(msg, seq):
            self.send_frame(cid, data)
        self.seq = (seq + 1) & 0xFFFF
        return seq

    def send_frame(self, can_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def _poll(self) -> None:
        m = self.bus.recv(0.02)
        if m is not None:
            self._raw.append(m)
            self._pending += self.decoder.feed(m.arbitration_id, bytes(m.data))

    def next_raw(self, ids: set[int], timeout_s: float = REPLY_TIMEOUT_S) -> can.Message:
        """The next received CAN frame with an id in `ids` (others are skipped)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            while self._raw:
                m = self._raw.pop(0)
                if m.arbitration_id in ids:
                    return m
            self._poll()
        raise AssertionError("no such CAN frame from the rig")

    def close(self) -> None:
        self.bus.shutdown()


HEARTBEAT_S = 0.1
STREAM_GUARD_S = 120.0


def stream_until(client, reason: str, on_samples) -> None:
    """Stream (already started) with heartbeats every 100 ms, passing each SAMPLES message to
    on_samples, until a STATUS gives `reason` (periodic STATUS repeats it if one is lost). A
    FAULT STATUS, or no such STATUS in STREAM_GUARD_S, fails the test."""
    deadline = time.monotonic() + STREAM_GUARD_S
    next_beat = time.monotonic()
    while time.monotonic() < deadline:
        f = client.next(lambda f: isinstance(f.msg, (Samples, Status)))
        if isinstance(f.msg, Samples):
            on_samples(f.msg)
        elif f.msg.reason == reason:
            return
        else:
            assert f.msg.state != State.FAULT, f.msg
        if time.monotonic() >= next_beat:
            client.send(Heartbeat())
            next_beat = time.monotonic() + HEARTBEAT_S
    raise AssertionError(f"no STATUS with reason {reason!r}")


def slcan_bus(path: str) -> can.BusABC:
    """python-can's own slcan client on the emulated adapter (no 2 s sleep after open)."""
    return can.Bus(interface="slcan", channel=path, bitrate=1_000_000, sleep_after_open=0)


class RigMockProcess:
    """`rig mock` as a real subprocess: `url` is its first stdout line; `stop()` sends SIGTERM
    and returns the exit status and the `--fault-log` summary."""

    def __init__(self, scene: Path, link_args: list[str], log: Path, extra: list[str] = ()) -> None:
        self.log = log
        cmd = [sys.executable, "-m", "daq.cli", "mock", "--scene", str(scene), *link_args,
               "--fault-log", str(log), *extra]
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.url = self.proc.stdout.readline().strip()
        if not self.url:
            raise AssertionError(f"rig mock printed no URL: {self.proc.communicate()[1]}")

    def stop(self) -> tuple[int, dict, str]:
        self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=30)
        return self.proc.returncode, json.loads(self.log.read_text()), err


def host_stopped_discs(summary: dict) -> bool:
    """True if the host's last speed command before its link ended was all zeros, the stream
    was off then, and the emulator ends with the discs commanded to stop."""
    commands = [e for e in summary["events"] if e["what"] == "command" and e["detail"]["type"] == "SetSpeed"]
    ends = [e for e in summary["events"] if e["what"] in ("link closed", "stop requested")]
    return (summary["discs_stopped"] and bool(commands) and not any(commands[-1]["detail"]["disc_rates_rad_s"])
            and bool(ends) and not any(ends[0]["detail"]["target_rates_rad_s"]) and not ends[0]["detail"]["streaming"])


@contextmanager
def served(kind: LinkKind, scene: Path, tmp_path: Path, address: str):
    """The emulator of `scene` on a link of `kind`, as fast as the link carries and past the
    scene's duration: `rig mock` as a subprocess for a kind it offers, else in the test's process.
    `address`: for a kind that takes one and has no default. Yields (the spec a host opens,
    summary()); summary() stops the emulator and returns its final state and event log."""
    address = kind.default_address or address
    if kind.option is None:
        emu = EmulatorThread(make_emulator(load_scene(scene), kind, address, EmulatorConfig(realtime=False),
                                           unbounded=True)).start()

        def stop_thread() -> dict:
            emu.stop()
            return emu.emulator.summary()

        yield kind.host_spec.format(url=emu.url), stop_thread
        return
    proc = RigMockProcess(scene, [kind.option, *([address] if kind.address else []), "--fast"],
                          tmp_path / "mock.json")

    def stop_process() -> dict:
        rc, summary, err = proc.stop()
        assert rc == 0, err
        return summary

    try:
        yield kind.host_spec.format(url=proc.url), stop_process
    finally:
        if proc.proc.poll() is None:
            proc.proc.kill()
            proc.proc.wait()


def no_live_estimator(acquire_args) -> list[str]:
    """`rig acquire` options with `--method none` added unless they name a method: sessions that
    measure links, files and faults run the emulator as fast as it goes, where a live estimator
    would set the pace and, on a loaded machine, starve the host into the rig's watchdog."""
    args = list(acquire_args)
    return args if "--method" in args else [*args, "--method", "none"]
