"""Writes frames.json: protocol test vectors built from docs/protocol.md by hand (struct, zlib and a
reference COBS written here), independently of the wire package. Run: python tests/vectors/make_vectors.py
"""
from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

OUT = Path(__file__).with_name("frames.json")


def cobs_encode(data: bytes) -> bytes:
    """Reference COBS (Cheshire and Baker 1999): each block is a code byte then code-1 non-zero bytes;
    a 0xFF block implies no zero, and a final empty block after one is left out."""
    out, block = bytearray(), bytearray()
    full_block_last = False
    for b in data:
        full_block_last = False
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
                full_block_last = True
    if not full_block_last:
        out += bytes([len(block) + 1]) + block
    return bytes(out)


def frame(msg_type: int, seq: int, payload: bytes, crc_xor: int = 0) -> bytes:
    body = struct.pack("<BH", msg_type, seq) + payload
    return cobs_encode(body + struct.pack("<I", zlib.crc32(body) ^ crc_xor)) + b"\x00"


def s8(text: str) -> bytes:
    raw = text.encode()
    return bytes([len(raw)]) + raw


def ok(name: str, msg_type: int, seq: int, payload: bytes, fields: dict) -> dict:
    return {"name": name, "hex": frame(msg_type, seq, payload).hex(), "kind": "ok", "type": msg_type, "seq": seq,
            "fields": fields}


def bad(name: str, raw: bytes, kind: str) -> dict:
    return {"name": name, "hex": raw.hex(), "kind": kind}


def serial_vectors() -> list[dict]:
    info = dict(
        ack_seq=1, protocol_version=1, disc_count=3, encoder_cpr=4096, odr_hz=1000.0,
        accel_lsb_m_s2=0.000125, accel_full_scale_m_s2=39.2266, max_rate_rad_s=150.0,
        radius_m=[0.01, 0.0125, 0.015], centre_m=[[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05]],
        serial_number="RIG-42", firmware_version="2.3.1", extra={"board": "rev-b"},
    )
    extra = json.dumps(info["extra"], separators=(",", ":")).encode()
    info_payload = (
        struct.pack("<HHBI4d", 1, 1, 3, 4096, 1000.0, 0.000125, 39.2266, 150.0)
        + struct.pack("<3d", *info["radius_m"])
        + struct.pack("<9d", *[v for c in info["centre_m"] for v in c])
        + s8("RIG-42") + s8("2.3.1") + struct.pack("<H", len(extra)) + extra
    )
    rows = [
        (4294967000, [1000, -2000, 2147483647], [0, 4095, 17], [99.5, -100.25, 0.0]),
        (4294967250, [-2147483648, 0, 1], [1, 2, 3], [99.75, -100.0, 0.5]),
        (204, [5, 6, 7], [4094, 0, 65535], [100.0, -99.875, 1.0]),
    ]
    samples_payload = struct.pack("<IH", 0xFFFFFFFE, len(rows)) + b"".join(
        struct.pack("<I3i3I3f", t, *a, *e, *r) for t, a, e, r in rows
    )
    samples_fields = {
        "first_seq": 0xFFFFFFFE,
        "t_us": [r[0] for r in rows],
        "accel_counts": [r[1] for r in rows],
        "encoder_counts": [r[2] for r in rows],
        "disc_rate_rad_s": [r[3] for r in rows],
    }
    v = [
        ok("hello", 0x01, 0, struct.pack("<H", 1), {"protocol_version": 1}),
        ok("set_speed", 0x02, 1, struct.pack("<3f", 100.0, -50.5, 0.25), {"disc_rates_rad_s": [100.0, -50.5, 0.25]}),
        ok("start_stream", 0x03, 2, b"", {}),
        ok("stop_stream", 0x04, 0xFFFF, b"", {}),
        ok("heartbeat", 0x05, 3, b"", {}),
        ok("info", 0x81, 0, info_payload, info),
        ok("status_fault", 0x82, 9,
           struct.pack("<BH3f", 4, 0x0001, 0.5, -0.25, 0.0) + s8("watchdog: no host frame for 500 ms"),
           {"state": 4, "fault_flags": 1, "disc_rate_rad_s": [0.5, -0.25, 0.0],
            "reason": "watchdog: no host frame for 500 ms"}),
        ok("status_idle", 0x82, 10, struct.pack("<BH3f", 0, 0, 0.0, 0.0, 0.0) + s8(""),
           {"state": 0, "fault_flags": 0, "disc_rate_rad_s": [0.0, 0.0, 0.0], "reason": ""}),
        ok("samples_wrapping", 0x83, 11, samples_payload, samples_fields),
        ok("samples_empty", 0x83, 12, struct.pack("<IH", 7, 0),
           {"first_seq": 7, "t_us": [], "accel_counts": [], "encoder_counts": [], "disc_rate_rad_s": []}),
        ok("ack", 0x84, 13, struct.pack("<HB", 1, 0x02), {"ack_seq": 1, "ack_type": 2}),
        ok("nak", 0x85, 14, struct.pack("<HBB", 1, 0x02, 3) + s8("|rate| 300 > 150 rad/s"),
           {"ack_seq": 1, "ack_type": 2, "code": 3, "detail": "|rate| 300 > 150 rad/s"}),
        ok("long_payload_cobs_blocks", 0x83, 15,
           struct.pack("<IH", 100, 8)
           + b"".join(struct.pack("<I3i3I3f", 1000 * i, i, -i, 0, i, i, i, 1.0, 2.0, 3.0) for i in range(8)),
           {"first_seq": 100, "t_us": [1000 * i for i in range(8)], "accel_counts": [[i, -i, 0] for i in range(8)],
            "encoder_counts": [[i, i, i] for i in range(8)], "disc_rate_rad_s": [[1.0, 2.0, 3.0]] * 8}),
    ]
    good_set_speed = frame(0x02, 1, struct.pack("<3f", 100.0, -50.5, 0.25))
    v += [
        bad("bad_crc", frame(0x02, 1, struct.pack("<3f", 100.0, -50.5, 0.25), crc_xor=0x00000100), "crc_errors"),
        bad("bad_crc_samples", frame(0x83, 11, samples_payload, crc_xor=0x80000000), "crc_errors"),
        # a code byte pointing past the end of the frame
        bad("bad_cobs_overrun", b"\x09\x02\x01\x00", "cobs_errors"),
        # well-formed COBS, but 4 bytes: too short for type, seq and CRC
        bad("short_frame", cobs_encode(b"\x05\x00\x00\x01") + b"\x00", "short_frames"),
        bad("unknown_type", frame(0x42, 5, b"\x01\x02"), "unknown_types"),
        bad("bad_payload_set_speed_short", frame(0x02, 6, struct.pack("<2f", 1.0, 2.0)), "bad_payloads"),
        bad("bad_payload_samples_count", frame(0x83, 7, struct.pack("<IH", 0, 2) + bytes(40)), "bad_payloads"),
        bad("bad_payload_status_state", frame(0x82, 8, struct.pack("<BH3f", 9, 0, 0, 0, 0) + s8("")), "bad_payloads"),
    ]
    assert good_set_speed.hex() == v[1]["hex"]
    return v


def can_vectors() -> list[dict]:
    """CAN frames packed by hand from the signal table of docs/protocol.md."""
    def rate(r: float) -> int:
        return round(r / 0.01)

    return [
        {"name": "hello", "id": 0x010, "data": struct.pack("<HH", 7, 1).hex(), "type": 0x01, "seq": 7,
         "fields": {"protocol_version": 1}},
        {"name": "set_speed", "id": 0x011, "data": struct.pack("<Hhhh", 8, rate(100.0), rate(-50.5), rate(0.25)).hex(),
         "type": 0x02, "seq": 8, "fields": {"disc_rates_rad_s": [100.0, -50.5, 0.25]}},
        {"name": "start_stream", "id": 0x012, "data": struct.pack("<H", 9).hex(), "type": 0x03, "seq": 9, "fields": {}},
        {"name": "stop_stream", "id": 0x013, "data": struct.pack("<H", 10).hex(), "type": 0x04, "seq": 10,
         "fields": {}},
        {"name": "heartbeat", "id": 0x014, "data": struct.pack("<H", 11).hex(), "type": 0x05, "seq": 11, "fields": {}},
        {"name": "ack", "id": 0x020, "data": struct.pack("<HB", 8, 0x02).hex(), "type": 0x84, "seq": 0,
         "fields": {"ack_seq": 8, "ack_type": 2}},
        {"name": "nak", "id": 0x021, "data": struct.pack("<HBB", 8, 0x02, 3).hex(), "type": 0x85, "seq": 0,
         "fields": {"ack_seq": 8, "ack_type": 2, "code": 3}},
        {"name": "status", "id": 0x022,
         "data": struct.pack("<Hhhh", 4 | (0x021 << 4), rate(1.5), rate(-2.0), rate(0.0)).hex(),
         "type": 0x82, "seq": 0, "fields": {"state": 4, "fault_flags": 0x021, "disc_rate_rad_s": [1.5, -2.0, 0.0]}},
    ]


def can_row_vectors() -> dict:
    """Two rows (seq 65535 and 0: the 16-bit counter wraps) as their eight frames."""
    rows = [
        (65535, 123456, [100, -200, 2000000], [1, 2, 65535], 99.5),
        (65536, 123706, [-5, 6, -7], [3, 4, 5], -100.25),
    ]
    frames = []
    for seq, t, accel, enc, r in rows:
        s16 = seq & 0xFFFF
        frames.append([0x100, struct.pack("<HIh", s16, t, round(r / 0.01)).hex()])
        for k in range(3):
            frames.append([0x101 + k, struct.pack("<HiH", s16, accel[k], enc[k]).hex()])
    return {
        "frames": frames,
        "first_seq": 65535,
        "t_us": [r[1] for r in rows],
        "accel_counts": [r[2] for r in rows],
        "encoder_counts": [r[3] for r in rows],
        "rate_disc": [65535 % 3, 0 % 3],
        "rate_rad_s": [r[4] for r in rows],
    }


if __name__ == "__main__":
    doc = {
        "about": "Rig protocol v1 vectors (docs/protocol.md), generated by make_vectors.py without the wire package.",
        "serial": serial_vectors(),
        "can": can_vectors(),
        "can_rows": can_row_vectors(),
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {OUT}")
