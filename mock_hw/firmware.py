"""The rig controller's firmware as a state machine driven by the `Simulator`: it answers the
host's commands, turns simulated samples into SAMPLES messages (quantised as on the wire) and
runs the heartbeat watchdog. No I/O and no clock of its own: the caller passes the time, so the
same inputs give the same outputs (docs/mock.md, "Firmware")."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.riginfo import RigInfo
from wire import (
    PROTOCOL_VERSION,
    Ack,
    ErrorCode,
    Fault,
    Frame,
    Heartbeat,
    Hello,
    Info,
    Message,
    MsgType,
    Nak,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
    StopStream,
    accel_to_counts,
    angle_to_counts,
    time_to_us,
)

WATCHDOG_S = 0.5
"""With no valid host frame for this long, the discs are commanded to stop and the stream ends
(the rig's; an emulator may be given another, `Firmware(watchdog_s=...)`)."""

AT_SPEED_TOLERANCE = 0.02
AT_SPEED_MIN_RAD_S = 1.0
"""A disc is at speed when ||measured| - |target|| <= max(2 % of |target|, 1 rad/s)."""

REASON_LINK_CLOSED = "host link closed"
REASON_REBOOT = "rebooted"
REASON_END_OF_SCENE = "end of scene"


@dataclass(frozen=True)
class Boot:
    """Where the current boot began: sequence numbers and the device clock count from here."""

    sample_index: int = 0
    t_s: float = 0.0


class Firmware:
    """State: commanded disc rates, streaming on/off, latched fault flags, the watchdog.

    Sample rows come from outside (`samples_for`) so that pacing is the caller's business; the
    firmware knows which row of the Simulator's output is next (`sample_index`) and numbers
    rows from the current boot."""

    def __init__(self, info: RigInfo, set_target_rates, initial_target_rates_rad_s, initial_disc_rates_rad_s,
                 watchdog_s: float = WATCHDOG_S) -> None:
        self.info = info
        self.watchdog_s = watchdog_s
        self._set_target_rates = set_target_rates
        self.target_rates_rad_s = np.array(initial_target_rates_rad_s, dtype=np.float64)
        self.measured_rad_s = np.array(initial_disc_rates_rad_s, dtype=np.float64)
        self.streaming = False
        self.fault_flags = 0
        self.reason = ""
        self.sample_index = 0
        self.boot = Boot()
        self._last_host_s: float | None = None
        """Time of the last valid host frame; None while the watchdog is disarmed."""
        self._reported: tuple | None = None

    # --- state --------------------------------------------------------------------------------
    @property
    def state(self) -> State:
        """FAULT > STREAMING > SPINNING_UP > AT_SPEED > IDLE (docs/protocol.md)."""
        if self.fault_flags & Fault.WATCHDOG:
            return State.FAULT
        if self.streaming:
            return State.STREAMING
        target = np.abs(self.target_rates_rad_s)  # magnitudes: a spin-reversal scene flips the sign itself
        tol = np.maximum(AT_SPEED_TOLERANCE * target, AT_SPEED_MIN_RAD_S)
        if np.any(np.abs(np.abs(self.measured_rad_s) - target) > tol):
            return State.SPINNING_UP
        return State.IDLE if not np.any(self.target_rates_rad_s) else State.AT_SPEED

    @property
    def discs_stopped(self) -> bool:
        """All discs commanded to rate 0."""
        return not np.any(self.target_rates_rad_s)

    def status(self) -> Status:
        rates = tuple(float(r) for r in self.measured_rad_s)
        return Status(self.state, self.fault_flags, rates, self.reason)

    def status_if_changed(self) -> list[Message]:
        """A STATUS when the state or the fault flags changed since the last STATUS sent."""
        key = (self.state, self.fault_flags)
        return [] if key == self._reported else [self.sent(self.status())]

    def sent(self, status: Status) -> Status:
        """Note that `status` goes to the host (so an unchanged state is not reported again)."""
        self._reported = (status.state, status.fault_flags)
        return status

    # --- host commands ------------------------------------------------------------------------
    def handle(self, frame: Frame, now_s: float) -> list[Message]:
        """The reply to one valid host frame (and feeds the watchdog)."""
        self._last_host_s = now_s
        msg, seq = frame.msg, frame.seq
        if isinstance(msg, Hello):
            if msg.protocol_version != PROTOCOL_VERSION:
                return [Nak(seq, MsgType.HELLO, ErrorCode.UNSUPPORTED_VERSION,
                            f"rig speaks protocol {PROTOCOL_VERSION}, host asked for {msg.protocol_version}")]
            self.fault_flags = 0
            self.reason = ""
            return [Info(seq, self.info)]
        if isinstance(msg, Heartbeat):
            return [self.sent(self.status())]
        if isinstance(msg, SetSpeed):
            return [self._set_disc_rates(seq, msg.disc_rates_rad_s)]
        if isinstance(msg, StartStream):
            if self.state == State.FAULT:
                return [Nak(seq, MsgType.START_STREAM, ErrorCode.WRONG_STATE,
                            f"in FAULT ({self.reason}): send HELLO first")]
            self.streaming = True
            return [Ack(seq, MsgType.START_STREAM)]
        if isinstance(msg, StopStream):
            self.streaming = False
            return [Ack(seq, MsgType.STOP_STREAM)]
        return [Nak(seq, msg.TYPE, ErrorCode.UNKNOWN_TYPE, f"{msg.TYPE.name} is not a command")]

    def _set_disc_rates(self, seq: int, rates) -> Message:
        limit = self.info.max_rate_rad_s
        if not all(math.isfinite(r) and abs(r) <= limit for r in rates):
            return Nak(seq, MsgType.SET_SPEED, ErrorCode.SPEED_OUT_OF_RANGE,
                       f"|rate| must be <= {limit:g} rad/s, got {', '.join(f'{r:g}' for r in rates)}")
        if self.state == State.FAULT and any(rates):  # stopping is always allowed
            return Nak(seq, MsgType.SET_SPEED, ErrorCode.WRONG_STATE,
                       f"in FAULT ({self.reason}): send HELLO first")
        self._command_rates(rates)
        return Ack(seq, MsgType.SET_SPEED)

    def rejected(self, msg_type: int, seq: int, counter: str) -> Nak:
        """The NAK for a well-framed host frame that could not be decoded (it still counts as
        host traffic for nobody: the watchdog wants valid frames)."""
        if counter == "unknown_types":
            return Nak(seq, msg_type, ErrorCode.UNKNOWN_TYPE, f"type 0x{msg_type:02x}")
        return Nak(seq, msg_type, ErrorCode.BAD_PAYLOAD, "malformed payload")

    def _command_rates(self, rates) -> None:
        self.target_rates_rad_s = np.array(rates, dtype=np.float64)
        self._set_target_rates(self.target_rates_rad_s.copy())

    # --- safety -------------------------------------------------------------------------------
    @property
    def watchdog_armed(self) -> bool:
        """Armed while a host that has spoken has a disc spinning or the stream on (docs/protocol.md)."""
        return self._last_host_s is not None and (self.streaming or not self.discs_stopped)

    def watchdog_deadline(self) -> float | None:
        """When the watchdog trips if no valid host frame arrives before; None while disarmed."""
        return self._last_host_s + self.watchdog_s if self.watchdog_armed else None

    def check_watchdog(self, now_s: float) -> bool:
        """Trip the watchdog if its deadline has passed: discs commanded to stop, stream off,
        FAULT with the WATCHDOG flag latched until the next HELLO. True if it tripped now."""
        deadline = self.watchdog_deadline()
        if deadline is None or now_s < deadline:
            return False
        self._last_host_s = None
        self._safe_stop(f"watchdog: no host frame for {self.watchdog_s * 1000:.0f} ms")
        self.fault_flags |= Fault.WATCHDOG
        return True

    def host_lost(self) -> None:
        """The link closed: the same safe stop, without a fault (the next host starts afresh)."""
        self._last_host_s = None
        self._safe_stop(REASON_LINK_CLOSED)
        self._reported = None

    def end_of_scene(self) -> None:
        """The Simulator has no more samples: the stream ends and the discs stop."""
        self._safe_stop(REASON_END_OF_SCENE)

    def reboot(self, t_s: float, resume_stream: bool) -> None:
        """Restart at model time t_s: sequence numbers and device clock restart at 0, faults clear;
        the discs stop and the stream ends unless `resume_stream`."""
        self.boot = Boot(self.sample_index, t_s)
        self.fault_flags = 0
        self._last_host_s = None if not resume_stream else self._last_host_s
        if not resume_stream:
            self._safe_stop(REASON_REBOOT)
        else:
            self.reason = REASON_REBOOT

    def _safe_stop(self, reason: str) -> None:
        self.streaming = False
        if not self.discs_stopped:
            self._command_rates((0.0, 0.0, 0.0))
        self.reason = reason

    # --- samples ------------------------------------------------------------------------------
    def samples_for(self, batch: SampleBatch, rows_per_message: int) -> list[Samples]:
        """Account for the next rows of the Simulator's output; the SAMPLES messages carrying
        them if streaming (none otherwise). Quantised as docs/protocol.md says."""
        n = len(batch)
        if n == 0:
            return []
        first_index = self.sample_index
        self.sample_index += n
        self.measured_rad_s = np.array(batch.disc_rate_rad_s[-1], dtype=np.float64)
        if not self.streaming:
            return []
        info = self.info
        accel = accel_to_counts(batch.accel_m_s2, info.accel_lsb_m_s2, info.accel_full_scale_m_s2)
        if np.any(np.abs(batch.accel_m_s2) >= info.accel_full_scale_m_s2):
            self.fault_flags |= Fault.ACCEL_SATURATED
        enc = angle_to_counts(batch.angle_rad, info.encoder_cpr)
        t_us = time_to_us(batch.t_s - self.boot.t_s)
        first_seq = first_index - self.boot.sample_index
        return [
            Samples.build(first_seq + i, t_us[i:i + rows_per_message], accel[i:i + rows_per_message],
                          enc[i:i + rows_per_message], batch.disc_rate_rad_s[i:i + rows_per_message])
            for i in range(0, n, rows_per_message)
        ]

    def overrun(self) -> None:
        """Rows produced in real time that the link could not take were dropped."""
        self.fault_flags |= Fault.TX_OVERRUN
