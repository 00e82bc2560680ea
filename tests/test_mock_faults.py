"""Fault injection: seeded and reproducible, and what the host sees is what was injected (rows
lost = rows in dropped frames, repeats = rows in duplicated frames, no corrupted row ever
decoded), plus stall, reboot and disconnect at their model times."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import serial

from mock_hw.emulator import EmulatorConfig
from mock_hw.faults import FaultConfig, FaultInjector
from mock_hw.model import Simulator, load_scene
from mock_hw.serve import EmulatorThread, make_emulator
from mock_support import REPLY_TIMEOUT_S, RawSerial, scene_table, stream_until, write_scene
from rigcore.batch import SampleBatch
from wire import Hello, Samples, StartStream

ODR_HZ = 1000.0
DURATION_S = 3.0


@pytest.fixture(scope="module")
def scene_path(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("faults") / "scene.toml",
                       scene_table(odr_hz=ODR_HZ, duration_s=DURATION_S))


@pytest.fixture(scope="module")
def reference(scene_path):
    """The whole scene as `rig sim` has it (the stream below sends no SET_SPEED)."""
    sim = Simulator(load_scene(scene_path))
    return sim.next_block(10**6).samples, sim.rig_info()


class Run:
    """One stream of the whole (bounded) scene to a raw client, under `faults`."""

    def __init__(self, scene_path, faults: FaultConfig, kind: str = "pty") -> None:
        self.thread = EmulatorThread(make_emulator(load_scene(scene_path), kind, None,
                                                   EmulatorConfig(realtime=False, faults=faults))).start()
        self.samples: list[tuple[float, Samples]] = []
        """(host receive time, message) of every SAMPLES frame decoded."""
        self.client = RawSerial(self.thread.url)

    def stream_to_end(self, until: str = "end of scene") -> "Run":
        """Until a STATUS gives `until` as its reason."""
        self.client.send(Hello())
        self.client.send(StartStream())
        stream_until(self.client, until, lambda m: self.samples.append((time.time(), m)))
        return self

    def finish(self) -> dict:
        self.client.close()
        self.thread.stop()
        return self.thread.emulator.summary()

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(first_seq + i, row) of every row received, duplicates included, in order."""
        seq = np.concatenate([m.first_seq + np.arange(len(m)) for _, m in self.samples])
        return seq, np.concatenate([m.rows for _, m in self.samples])


def assert_rows_true(seq, rows, reference, boot_index=0, boot_t_s=0.0):
    """Every received row is the Simulator's row at its index (after the given boot)."""
    ref, info = reference
    idx = seq + boot_index
    np.testing.assert_array_equal(rows["t_us"], np.rint((ref.t_s[idx] - boot_t_s) * 1e6))
    assert (np.max(np.abs(rows["accel_counts"] * info.accel_lsb_m_s2 - ref.accel_m_s2[idx]))
            <= 0.5 * info.accel_lsb_m_s2 * (1 + 1e-9))


# --- the injector on its own --------------------------------------------------------------------
def frames(n: int, size: int = 200) -> list[bytes]:
    rng = np.random.default_rng(1)
    return [bytes(rng.integers(1, 256, size, dtype=np.uint8)) for _ in range(n)]


def fates(inj: FaultInjector, fs: list[bytes]) -> list[tuple[bytes, ...]]:
    return [tuple(inj.apply(f, stream=True, rows=5)) for f in fs]


CFG = FaultConfig(bit_error_rate=2e-4, drop_rate=0.05, duplicate_rate=0.03)


def test_injector_same_seed_same_faults_other_seed_other_faults():
    fs = frames(3000)
    assert fates(FaultInjector(CFG, 5), fs) == fates(FaultInjector(CFG, 5), fs)
    assert fates(FaultInjector(CFG, 5), fs) != fates(FaultInjector(CFG, 6), fs)


def test_control_frames_do_not_shift_which_sample_frames_are_hit():
    fs = frames(2000)
    alone = fates(FaultInjector(CFG, 9), fs)
    inj = FaultInjector(CFG, 9)
    mixed = []
    for i, f in enumerate(fs):
        if i % 7 == 0:
            inj.apply(b"\x01\x02\x03", stream=False)
        mixed.append(tuple(inj.apply(f, stream=True, rows=5)))
    assert mixed == alone


def test_injected_counts_follow_the_rates():
    n, size = 20000, 100
    inj = FaultInjector(CFG, 3)
    out = [inj.apply(f, stream=True, rows=5) for f in frames(n, size)]
    c = inj.counters

    def within(count, trials, p):  # 6 sigma of a binomial
        return abs(count - trials * p) <= 6 * math.sqrt(trials * p * (1 - p))

    assert within(c.frames_dropped, n, CFG.drop_rate)
    assert within(c.frames_duplicated, n - c.frames_dropped, CFG.duplicate_rate)
    copies = sum(len(o) for o in out)
    assert copies == n - c.frames_dropped + c.frames_duplicated
    assert within(c.bits_flipped, copies * size, CFG.bit_error_rate)
    corrupted = sum(1 for o, f in zip(out, frames(n, size)) for x in o if x != f)
    assert corrupted == c.frames_corrupted and c.sample_rows_corrupted == 5 * corrupted


# --- through the emulator -----------------------------------------------------------------------
def test_drops_and_duplicates_are_exactly_what_the_host_sees(scene_path, reference):
    run = Run(scene_path, FaultConfig(drop_rate=0.05, duplicate_rate=0.05, seed=21)).stream_to_end()
    s = run.finish()
    seq, rows = run.rows()
    assert_rows_true(seq, rows, reference)
    inj = s["injected"]
    n_total = len(reference[0])
    distinct = np.unique(seq)
    assert inj["sample_rows_dropped"] > 0 and inj["sample_rows_duplicated"] > 0
    assert n_total - len(distinct) == inj["sample_rows_dropped"]
    assert len(seq) - len(distinct) == inj["sample_rows_duplicated"]


def test_bit_errors_never_reach_the_samples(scene_path, reference):
    run = Run(scene_path, FaultConfig(bit_error_rate=2e-5, seed=4)).stream_to_end()
    s = run.finish()
    seq, rows = run.rows()
    assert_rows_true(seq, rows, reference)  # CRC-32: a damaged frame is dropped, never decoded
    inj = s["injected"]
    dec = run.client.decoder
    assert inj["frames_corrupted"] > 0 and dec.errors > 0
    assert len(reference[0]) - len(np.unique(seq)) >= inj["sample_rows_corrupted"]


def test_same_seed_same_losses_other_seed_other_losses(scene_path):
    def missing(seed: int) -> tuple[set, dict]:
        run = Run(scene_path, FaultConfig(drop_rate=0.05, seed=seed)).stream_to_end()
        inj = run.finish()["injected"]
        got = set(run.rows()[0].tolist())
        return set(range(int(ODR_HZ * DURATION_S))) - got, inj["by_class"]["stream"]

    a, b, c = missing(8), missing(8), missing(80)
    assert a == b and a[0] and a != c


@pytest.mark.parametrize("mode", ["streaming", "idle"])
def test_reboot_restarts_sequence_and_device_clock(scene_path, reference, mode):
    at_s = 1.0
    run = Run(scene_path, FaultConfig(reboot_at_s=at_s, reboot_to=mode))
    run.stream_to_end(until="end of scene" if mode == "streaming" else "rebooted")
    s = run.finish()
    seq, rows = run.rows()
    ref_t = reference[0].t_s
    k0 = int(np.searchsorted(ref_t, at_s))
    back = int(np.flatnonzero(np.diff(seq) < 0)[0]) + 1 if mode == "streaming" else len(seq)
    np.testing.assert_array_equal(seq[:back], np.arange(k0))  # the first boot: rows before at_s
    assert_rows_true(seq[:back], rows[:back], reference)
    if mode == "streaming":
        np.testing.assert_array_equal(seq[back:], np.arange(len(ref_t) - k0))  # from 0 again
        assert_rows_true(seq[back:], rows[back:], reference, boot_index=k0, boot_t_s=at_s)
    else:
        assert s["discs_stopped"] and any(e["what"] == "reboot injected" for e in s["events"])
    assert s["injected"]["reboots"] == 1


def test_stall_holds_rows_back_without_losing_any(scene_path, reference):
    at_s, stall_ms = 1.0, 300.0
    run = Run(scene_path, FaultConfig(stall_at_s=at_s, stall_ms=stall_ms)).stream_to_end()
    s = run.finish()
    seq, rows = run.rows()
    np.testing.assert_array_equal(seq, np.arange(len(reference[0])))
    stall = next(e for e in s["events"] if e["what"] == "stall injected")
    first_after = next(t for t, m in run.samples if m.t_us[-1] >= at_s * 1e6)
    assert first_after >= stall["t_wall_s"] + stall_ms / 1000.0  # nothing after at_s came early
    assert s["injected"]["stalls"] == 1


def test_disconnect_closes_the_link_and_the_next_client_is_served(scene_path, reference):
    at_s = 1.0
    run = Run(scene_path, FaultConfig(disconnect_at_s=at_s), kind="tcp")
    with pytest.raises((AssertionError, serial.SerialException, OSError)):
        run.stream_to_end()  # the stream stops at at_s and the connection ends
    seq, rows = run.rows()
    assert len(seq) and reference[0].t_s[seq[-1]] < at_s
    assert_rows_true(seq, rows, reference)
    run.client.close()
    again = RawSerial(run.thread.url)
    again.send(Hello())
    again.send(StartStream())  # the rows go on from the model time the link ended at, numbered as ever
    m = again.next(lambda f: isinstance(f.msg, Samples), REPLY_TIMEOUT_S).msg
    again.close()
    sim = Simulator(load_scene(scene_path))  # the rig stopped the discs when the link ended at at_s
    before = sim.next_until(at_s).samples
    sim.set_target_rates((0.0, 0.0, 0.0))
    after = sim.next_block(10**6).samples
    assert m.first_seq > seq[-1]
    assert_rows_true(m.first_seq + np.arange(len(m)), m.rows, (SampleBatch.concat([before, after]), reference[1]))
    s = run.finish()
    assert s["injected"]["disconnects"] == 1 and s["discs_stopped"] and s["clients"] == 2
