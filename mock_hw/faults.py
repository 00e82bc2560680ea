"""Fault injection: what to break on the link and when (`FaultConfig`, from the scene's
`[faults]` table and the `rig mock` options), and the seeded injector that breaks outgoing
frames and counts what it did, so tests can compare injected with detected."""
from __future__ import annotations

import typing
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Callable

import numpy as np

from rigcore.config import Where, field_value, read_config, setting
from rigcore.errors import SceneError, UserError

REBOOT_TO = ("idle", "streaming")


def _probability(default: float, help: str):
    return setting(default, help, ge=0.0, le=1.0)


def _time_s(help: str):
    return setting(None, help, ge=0.0)


@dataclass(frozen=True)
class FaultConfig:
    """What to inject. Rates are probabilities; times are model seconds (the device clock until
    the first reboot)."""

    bit_error_rate: float = _probability(0.0, "Probability that a byte of an outgoing frame (after framing) has one "
                                              "bit flipped.")
    drop_rate: float = _probability(0.0, "Probability that an outgoing frame is not sent.")
    duplicate_rate: float = _probability(0.0, "Probability that an outgoing frame is sent twice.")
    stall_at_s: float | None = _time_s("Model time at which the rig stops sending for `stall_ms` (wall-clock) "
                                       "milliseconds.")
    stall_ms: float = setting(0.0, ge=0.0)
    reboot_at_s: float | None = _time_s("Model time at which the rig reboots: sample sequence and device clock "
                                        "restart at 0.")
    reboot_to: str = setting("idle", "State after the reboot: 'idle' (discs stopped, stream off, as after "
                                     "power-up) or 'streaming' (the stream goes on with the new sequence and "
                                     "clock).", choices=REBOOT_TO)
    disconnect_at_s: float | None = _time_s("Model time at which the rig closes the link (host loss for the rig).")
    seed: int | None = setting(None, "Seed of the injector's random draws; None: the scene's seed.", ge=0)

    @property
    def any_frame_faults(self) -> bool:
        return self.bit_error_rate > 0 or self.drop_rate > 0 or self.duplicate_rate > 0

    def validated(self, label: Callable[[str], str], error: type[UserError] = UserError) -> "FaultConfig":
        """Self, or `error` with a message naming the key as `label(key)` (a command-line option)
        and the bound."""
        return self._checked(Where("", error=error, label=label))

    def _checked(self, where: Where) -> "FaultConfig":
        hints = typing.get_type_hints(FaultConfig)
        for f in fields(self):
            field_value(f, hints[f.name], getattr(self, f.name), where)
        if self.stall_at_s is not None and self.stall_ms <= 0:
            raise where.fail("stall_ms", f"must be > 0 when {where.name('stall_at_s')} is given")
        return self

    @staticmethod
    def from_table(table: dict, file: str) -> "FaultConfig":
        """From a scene's `[faults]` table; unknown keys and bad values raise SceneError naming
        the file, the key and the bound."""
        where = Where(file, "faults", SceneError)
        return read_config(FaultConfig, table, where)._checked(where)

    def with_overrides(self, **values) -> "FaultConfig":
        """A copy with the given fields replaced, skipping those that are None."""
        return replace(self, **{k: v for k, v in values.items() if v is not None})


@dataclass
class FaultCounters:
    """What the injector did; `frames` counts frames offered to it (per class)."""

    stream_frames: int = 0
    control_frames: int = 0
    frames_dropped: int = 0
    frames_duplicated: int = 0
    frames_corrupted: int = 0
    """Frames sent with at least one flipped bit (a duplicate counts as a frame of its own)."""
    bits_flipped: int = 0
    sample_rows_dropped: int = 0
    """Rows inside dropped SAMPLES frames."""
    sample_rows_duplicated: int = 0
    sample_rows_corrupted: int = 0
    """Rows inside SAMPLES frames sent with a flipped bit (counted once per corrupted copy)."""
    stalls: int = 0
    reboots: int = 0
    disconnects: int = 0
    by_class: dict = field(default_factory=lambda: {"stream": {}, "control": {}})
    """The frame counters split by class: 'stream' (SAMPLES) and 'control' (everything else)."""

    def to_dict(self) -> dict:
        return asdict(self)


class FaultInjector:
    """Breaks outgoing frames at the configured rates. SAMPLES frames ('stream') and all others
    ('control') draw from separate generators, so which sample frames are hit depends only on the
    seed and the sample stream, not on when STATUS or replies happened to be sent."""

    def __init__(self, config: FaultConfig, seed: int) -> None:
        self.config = config
        self.counters = FaultCounters()
        base = np.random.SeedSequence([seed, 0x5EED_FA17])
        stream_seq, control_seq = base.spawn(2)
        self._rng = {"stream": np.random.default_rng(stream_seq), "control": np.random.default_rng(control_seq)}

    def apply(self, frame: bytes, stream: bool, rows: int = 0) -> list[bytes]:
        """The copies of one encoded frame to send (none if dropped, two if duplicated), each
        possibly with bits flipped. `rows` is the number of sample rows it carries."""
        cls = "stream" if stream else "control"
        c = self.counters
        if stream:
            c.stream_frames += 1
        else:
            c.control_frames += 1
        cfg = self.config
        if not cfg.any_frame_faults:
            return [frame]
        rng = self._rng[cls]
        if cfg.drop_rate > 0 and rng.random() < cfg.drop_rate:
            self._count(cls, "frames_dropped")
            c.sample_rows_dropped += rows
            return []
        copies = [frame]
        if cfg.duplicate_rate > 0 and rng.random() < cfg.duplicate_rate:
            self._count(cls, "frames_duplicated")
            c.sample_rows_duplicated += rows
            copies.append(frame)
        if cfg.bit_error_rate > 0:
            copies = [self._flip_bits(f, rng, cls) for f in copies]
            c.sample_rows_corrupted += rows * sum(f is not frame for f in copies)
        return copies

    def _flip_bits(self, frame: bytes, rng: np.random.Generator, cls: str) -> bytes:
        hits = np.flatnonzero(rng.random(len(frame)) < self.config.bit_error_rate)
        if not len(hits):
            return frame
        bits = rng.integers(0, 8, size=len(hits))
        out = np.frombuffer(frame, dtype=np.uint8).copy()
        out[hits] ^= (1 << bits).astype(np.uint8)
        self._count(cls, "frames_corrupted")
        self.counters.bits_flipped += len(hits)
        self._count_by_class(cls, "bits_flipped", len(hits))
        return out.tobytes()

    def _count(self, cls: str, name: str) -> None:
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        self._count_by_class(cls, name, 1)

    def _count_by_class(self, cls: str, name: str, n: int) -> None:
        d = self.counters.by_class[cls]
        d[name] = d.get(name, 0) + n
