"""Bus-load arithmetic of the CAN mappings (docs/protocol.md, "Bus load" and "CAN FD"): the bit
length of classic and CAN FD base frames (11-bit ids) with and without worst-case stuffing,
and the share of the bus a row rate takes with the streaming control traffic.

`python -m wire.bus_load` prints the tables docs/protocol.md shows.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .can_map import CAN_BITRATE, CAN_CLASSIC, CAN_FD, CanMapping
from .messages import Heartbeat, Samples, State, Status

FD_ARBITRATION_BITS = 17 + 13
"""Bits of a CAN FD base frame at the nominal rate: SOF, id 11, RRS, IDE, FDF, res, BRS (17)
and, after the data phase, CRC delimiter, ACK slot and delimiter, EOF 7, intermission 3 (13)."""
FD_ARBITRATION_STUFF = (17 - 1) // 4
"""Worst-case dynamic stuff bits in the 17 arbitration bits."""
CONTROL_PER_S = 10
"""HEARTBEAT and its STATUS reply per second while streaming (classic frames on both mappings)."""
LOAD_LIMIT = 0.70
"""The load a rig's row rate must stay within (docs/protocol.md)."""


def classic_frame_bits(n_bytes: int, stuffed: bool = True) -> int:
    """A classic base frame: 47 + 8n bits, plus worst-case stuff bits over SOF..CRC."""
    return 47 + 8 * n_bytes + ((34 + 8 * n_bytes - 1) // 4 if stuffed else 0)


def fd_data_phase_bits(n_bytes: int, stuffed: bool = True) -> int:
    """The bits of a CAN FD frame sent at the data rate: ESI, DLC 4, the data, stuff count 4,
    CRC 17 (n <= 16) or 21, the fixed stuff bits of the CRC field (6 or 7), plus worst-case
    dynamic stuff bits over ESI..data."""
    crc, fixed = (17, 6) if n_bytes <= 16 else (21, 7)
    dynamic = math.ceil((5 + 8 * n_bytes) / 4) if stuffed else 0
    return 5 + 8 * n_bytes + dynamic + 4 + crc + fixed


def frame_time_s(data: bytes, fd: bool, data_bitrate: int | None, stuffed: bool = True,
                 nominal_bitrate: int = CAN_BITRATE) -> float:
    """Time one frame holds the bus."""
    if not fd:
        return classic_frame_bits(len(data), stuffed) / nominal_bitrate
    nominal = FD_ARBITRATION_BITS + (FD_ARBITRATION_STUFF if stuffed else 0)
    return nominal / nominal_bitrate + fd_data_phase_bits(len(data), stuffed) / data_bitrate


def _time_s(frames: list[tuple[int, bytes]], mapping: CanMapping, data_bitrate: int | None, stuffed: bool) -> float:
    return sum(frame_time_s(d, mapping.fd and len(d) > 8, data_bitrate, stuffed) for _, d in frames)


@dataclass(frozen=True)
class Load:
    """What a row rate costs on the bus."""

    rows_s: float
    frames_s: float
    busy_s_per_s: float
    """Bus time per second: the load, as a fraction."""

    @property
    def fits(self) -> bool:
        return self.busy_s_per_s <= LOAD_LIMIT


def row_time_s(mapping: CanMapping, data_bitrate: int | None = None, stuffed: bool = True) -> tuple[float, float]:
    """(bus time, frames) per row, rows sent in full frames (two a frame on CAN FD)."""
    n = 2 if mapping.fd else 1
    z = np.zeros((n, 3))
    frames = mapping.encode(Samples.build(0, np.zeros(n), z, z, z), 0)
    return _time_s(frames, mapping, data_bitrate or mapping.data_bitrate, stuffed) / n, len(frames) / n


def control_time_s(stuffed: bool = True) -> float:
    """Bus time per second of the streaming control traffic (HEARTBEAT + STATUS, classic)."""
    frames = CAN_CLASSIC.encode(Heartbeat(), 0) + CAN_CLASSIC.encode(Status(State.STREAMING, 0, (0, 0, 0)), 0)
    return CONTROL_PER_S * _time_s(frames, CAN_CLASSIC, None, stuffed)


def load(rows_s: float, mapping: CanMapping, data_bitrate: int | None = None, stuffed: bool = True) -> Load:
    t, frames = row_time_s(mapping, data_bitrate, stuffed)
    return Load(rows_s, rows_s * frames, rows_s * t + control_time_s(stuffed))


def max_rows_s(mapping: CanMapping, data_bitrate: int | None = None, stuffed: bool = True) -> int:
    """The highest row rate within LOAD_LIMIT."""
    t, _ = row_time_s(mapping, data_bitrate, stuffed)
    return math.floor((LOAD_LIMIT - control_time_s(stuffed)) / t)


def table(mapping: CanMapping, rates: tuple[int, ...], data_bitrate: int | None = None) -> list[str]:
    """Markdown rows: rows/s, frames/s, load worst case and unstuffed, fits or not."""
    out = []
    for r in rates:
        worst, plain = load(r, mapping, data_bitrate), load(r, mapping, data_bitrate, stuffed=False)
        verdict = "" if worst.fits else ": does not fit"
        out.append(f"| {r} | {worst.frames_s:.0f} | {100 * worst.busy_s_per_s:.1f} %{verdict} | "
                   f"({100 * plain.busy_s_per_s:.1f} %) |")
    return out


FD_TABLES = ((CAN_FD.data_bitrate, (1000, 2000, 4000, 8000)), (2_000_000, (1000, 2000, 4000)))
"""The CAN FD tables of docs/protocol.md: the mapping's 5 Mbit/s data phase, and 2 Mbit/s."""


def main() -> None:
    head = "| output data rate (rows/s) | frames/s | bus load worst case | (no stuffing) |\n|---|---|---|---|"
    print("classic CAN, 1 Mbit/s:")
    print(head, *table(CAN_CLASSIC, (500, 1000, 2000, 4000)), sep="\n")
    print(f"highest at <= {LOAD_LIMIT:.0%}: {max_rows_s(CAN_CLASSIC)} rows/s worst case, "
          f"{max_rows_s(CAN_CLASSIC, stuffed=False)} without stuffing")
    for rate, rows in FD_TABLES:
        print(f"\nCAN FD, 1 Mbit/s arbitration, {rate / 1e6:g} Mbit/s data phase:")
        print(head, *table(CAN_FD, rows, rate), sep="\n")
        print(f"highest at <= {LOAD_LIMIT:.0%}: {max_rows_s(CAN_FD, rate)} rows/s worst case, "
              f"{max_rows_s(CAN_FD, rate, stuffed=False)} without stuffing")


if __name__ == "__main__":
    main()
