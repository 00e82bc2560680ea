"""SAMPLES messages -> SampleBatch: scaling, unwrapping of the 32-bit sequence and clock, and
detection of gaps (lost rows), duplicates (repeated rows, dropped) and reboots (both reset)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.events import EventKind, SeqJump
from rigcore.riginfo import RigInfo
from wire import ROW_DTYPE, Samples, counts_to_accel, counts_to_angle

WRAP = 1 << 32
HALF = 1 << 31


def _signed32(x: int) -> int:
    return (x + HALF) % WRAP - HALF


def coalesce(msgs: list) -> list:
    """Runs of consecutive SAMPLES messages (each starting where the previous ended) joined into
    one, other messages kept in place: one vectorised pass per run instead of per frame."""
    out: list = []
    run: list[Samples] = []

    def close_run() -> None:
        if len(run) == 1:
            out.append(run[0])
        elif run:  # joined as bytes: numpy's concatenate of structured arrays costs ~50 us a call
            rows = np.concatenate([m.rows.view(np.uint8) for m in run]).view(ROW_DTYPE)
            out.append(Samples(run[0].first_seq, rows))
        run.clear()

    for m in msgs:
        if isinstance(m, Samples) and len(m):
            if run and m.first_seq != (run[-1].first_seq + len(run[-1])) % WRAP:
                close_run()
            run.append(m)
        else:
            close_run()
            out.append(m)
    close_run()
    return out


@dataclass
class Anomaly:
    """Something in the sample stream worth an event: a GAP, DUPLICATE or REBOOT; `rows` lost or
    dropped; `jump` the rows either side of a gap or reboot."""

    kind: EventKind
    detail: str
    rows: int
    jump: SeqJump | None = None


class SampleAssembler:
    """Turns consecutive SAMPLES messages of one rig into SampleBatch objects (vectorised).

    - sequence numbers and device clock are unwrapped across their 32-bit wrap (the clock also
      across long gaps, using the host clock to count whole wraps);
    - a forward jump of the sequence is a gap; rows repeating ones already delivered (the same
      row: sequence, device time and readings) are dropped; a sequence going back to rows never
      seen (a rig that rebooted on the same sample grid repeats sequence and clock, not the
      readings), or forward while the clock goes back, is a reboot: numbering restarts from the
      rig's counters.
    After `new_segment()` (a fresh START_STREAM) a forward jump is expected and not a gap."""

    def __init__(self, rig: RigInfo, history_rows: int = 8192) -> None:
        self.rig = rig
        self._hist_seq = np.full(history_rows, -1, dtype=np.int64)
        self._hist_rows = np.zeros(history_rows, dtype=ROW_DTYPE)
        self._expected: int | None = None
        """Unwrapped sequence number of the next row."""
        self._last_t_us = 0
        self._last_t_ext_us = 0
        self._last_host_s = math.nan
        self._segment_start = True

    def new_segment(self) -> None:
        self._segment_start = True

    def push(self, msg: Samples, host_time_s: float = math.nan) -> tuple[SampleBatch | None, list[Anomaly]]:
        """The new rows of `msg` as a batch (None if it brought none), and what was odd about it."""
        n = len(msg)
        if n == 0:
            return None, []
        t = msg.t_us
        anomalies: list[Anomaly] = []
        start = 0
        if self._expected is None:
            first_ext, t0_ext = msg.first_seq, int(t[0])
        else:
            d = _signed32(msg.first_seq - self._expected)
            clock_back = _signed32(int(t[0]) - self._last_t_us) < 0 and not self._long_pause(host_time_s)
            reboot = False
            if d < 0:
                start = self._repeated_rows(self._expected + d, msg.rows, -d)
                reboot = start < 0
                if start > 0:
                    s0 = self._expected + d
                    anomalies.append(Anomaly(EventKind.DUPLICATE,
                                             f"{start} repeated rows dropped (seq {s0}..{s0 + start - 1})", start))
            elif clock_back:
                reboot = True
            if reboot:
                start = 0
                first_ext, t0_ext = self._reboot(msg, self._expected - 1, anomalies)
            else:
                first_ext = self._expected + d
                if start < n:
                    t0_ext = self._last_t_ext_us + self._clock_step(int(t[start]), host_time_s)
                if d > 0 and not self._segment_start:
                    anomalies.append(Anomaly(EventKind.GAP, f"lost {d} rows (seq {self._expected}..{first_ext - 1})",
                                             d, self._jump(self._expected - 1, first_ext, t0_ext)))
        self._segment_start = False
        if start >= n:
            return None, anomalies
        t = t[start:]
        steps = (t[1:] - t[:-1]).astype(np.int64)  # uint32 subtraction wraps: the clock's own wrap
        t_ext = np.empty(len(t), dtype=np.int64)
        t_ext[0] = t0_ext
        np.cumsum(steps, out=t_ext[1:])
        t_ext[1:] += t0_ext
        seq = first_ext + start + np.arange(len(t), dtype=np.int64)
        rows = msg.rows[start:]
        batch = SampleBatch(
            t_s=t_ext / 1e6,
            accel_m_s2=counts_to_accel(rows["accel_counts"], self.rig.accel_lsb_m_s2),
            angle_rad=counts_to_angle(rows["encoder_counts"], self.rig.encoder_cpr),
            disc_rate_rad_s=rows["disc_rate_rad_s"].astype(np.float64),
            seq=seq,
            host_time_s=host_time_s,
        )
        self._remember(seq, rows)
        self._expected = int(seq[-1]) + 1
        self._last_t_us, self._last_t_ext_us, self._last_host_s = int(t[-1]), int(t_ext[-1]), host_time_s
        return batch, anomalies

    def _long_pause(self, host_time_s: float) -> bool:
        """Did the host see more than half a clock wrap (35.8 min) pass since the last row?"""
        return (host_time_s - self._last_host_s) * 1e6 > HALF

    def _clock_step(self, t_us: int, host_time_s: float) -> int:
        """Device microseconds since the last row: the wrapped difference plus whole wraps the host clock saw."""
        step = (t_us - self._last_t_us) % WRAP
        host_us = (host_time_s - self._last_host_s) * 1e6
        if math.isfinite(host_us):
            step += max(0, round((host_us - step) / WRAP)) * WRAP
        return step

    def _repeated_rows(self, first_ext: int, rows: np.ndarray, overlap: int) -> int:
        """How many leading rows repeat delivered ones, byte for byte (-1 if they do not match
        history: a reboot)."""
        if overlap > len(self._hist_seq) or first_ext < 0:
            return -1
        k = min(overlap, len(rows))
        seq = first_ext + np.arange(k, dtype=np.int64)
        idx = seq % len(self._hist_seq)
        if np.array_equal(self._hist_seq[idx], seq) and self._hist_rows[idx].tobytes() == rows[:k].tobytes():
            return k
        return -1

    def _reboot(self, msg: Samples, last_seq: int, anomalies: list[Anomaly]) -> tuple[int, int]:
        first_seq, t0_us = msg.first_seq, int(msg.t_us[0])
        anomalies.append(Anomaly(EventKind.REBOOT, f"rig counters restarted: seq {last_seq + 1} -> {first_seq}, "
                                                   f"clock {self._last_t_us} -> {t0_us} us",
                                 0, self._jump(last_seq, first_seq, t0_us)))
        self._hist_seq[:] = -1
        return first_seq, t0_us

    def _jump(self, last_seq: int, first_seq: int, first_t_us: int) -> SeqJump:
        """From the last row delivered to the first of the batch being made."""
        return SeqJump(last_seq, self._last_t_ext_us / 1e6, first_seq, first_t_us / 1e6)

    def _remember(self, seq: np.ndarray, rows: np.ndarray) -> None:
        keep = min(len(seq), len(self._hist_seq))
        idx = seq[-keep:] % len(self._hist_seq)
        self._hist_seq[idx] = seq[-keep:]
        self._hist_rows[idx] = rows[-keep:]
