"""The emulator against the protocol, byte for byte: scripted (sent, reply) exchanges from the
protocol's test vectors, a speed beyond the limit sent raw (no driver to refuse it first), the
heartbeat watchdog, and host loss with a new client, over every link (emulator on a thread)."""
from __future__ import annotations

import json
import struct

import can
import pytest
from cobs import cobs

from mock_hw.emulator import EmulatorConfig
from mock_hw.model import load_scene
from mock_hw.serve import EmulatorThread, make_emulator
from mock_support import REPLY_TIMEOUT_S, REPO, RawCan, RawSerial, reference_rows, scene_table, slcan_bus, write_scene
from wire import (
    Ack,
    ErrorCode,
    Fault,
    Heartbeat,
    Hello,
    Info,
    Nak,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
)

VECTORS = json.loads((REPO / "tests" / "vectors" / "frames.json").read_text())
SERIAL = {v["name"]: v for v in VECTORS["serial"]}
CAN_VEC = {v["name"]: v for v in VECTORS["can"]}


@pytest.fixture(scope="module")
def scene_path(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("conf") / "scene.toml", scene_table(odr_hz=1000.0))


class Bench:
    """An emulator on a thread plus a way to open raw clients to it."""

    def __init__(self, kind: str, scene_path, name: str) -> None:
        self.kind = kind
        address = f"conf-{name}" if kind == "virtual" else None
        self.thread = EmulatorThread(make_emulator(load_scene(scene_path), kind, address,
                                                   EmulatorConfig(realtime=False), unbounded=True)).start()
        self.url = self.thread.url

    def client(self):
        if self.kind in ("pty", "tcp"):
            return RawSerial(self.url)
        if self.kind == "slcan-pty":
            return RawCan(slcan_bus(self.url))
        return RawCan(can.Bus(interface="virtual", channel=self.url))

    def summary(self) -> dict:
        self.thread.stop()
        return self.thread.emulator.summary()


@pytest.fixture(params=["pty", "tcp", "slcan-pty", "virtual"])
def bench(request, scene_path):
    b = Bench(request.param, scene_path, request.node.name)
    yield b
    if b.thread._thread.is_alive():
        b.thread.stop()


@pytest.fixture(params=["pty", "tcp"])
def serial_bench(request, scene_path):
    b = Bench(request.param, scene_path, request.node.name)
    yield b
    b.thread.stop()


@pytest.fixture(params=["slcan-pty", "virtual"])
def can_bench(request, scene_path):
    b = Bench(request.param, scene_path, request.node.name)
    yield b
    b.thread.stop()


def is_reply(f) -> bool:
    return isinstance(f.msg, (Ack, Nak, Info))


def vector_bytes(name: str) -> bytes:
    return bytes.fromhex(SERIAL[name]["hex"])


def vector_head(name: str) -> tuple[int, int]:
    """(type, seq) of a damaged-payload vector, read with the cobs package alone."""
    body = cobs.decode(vector_bytes(name)[:-1])
    return body[0], int.from_bytes(body[1:3], "little")


def test_serial_vectors_exchange(serial_bench, scene_path):
    c = serial_bench.client()
    c.send_bytes(vector_bytes("hello"))
    info = c.next(is_reply)
    assert info.msg == Info(SERIAL["hello"]["seq"], reference_rows(scene_path, 0)[1])

    c.send_bytes(vector_bytes("set_speed"))
    assert c.next(is_reply).msg == Ack(SERIAL["set_speed"]["seq"], SERIAL["set_speed"]["type"])

    for name, code in (("unknown_type", ErrorCode.UNKNOWN_TYPE),
                       ("bad_payload_set_speed_short", ErrorCode.BAD_PAYLOAD)):
        c.send_bytes(vector_bytes(name))
        typ, seq = vector_head(name)
        nak = c.next(is_reply).msg
        assert isinstance(nak, Nak) and (nak.ack_seq, nak.ack_type, nak.code) == (seq, typ, code)

    for name in ("bad_crc", "short_frame", "bad_cobs_overrun"):  # dropped silently: no reply at all
        c.send_bytes(vector_bytes(name))
        c.send_bytes(vector_bytes("set_speed"))
        assert c.next(is_reply).msg == Ack(SERIAL["set_speed"]["seq"], SERIAL["set_speed"]["type"])

    c.send_bytes(vector_bytes("start_stream"))
    assert c.next(is_reply).msg == Ack(SERIAL["start_stream"]["seq"], SERIAL["start_stream"]["type"])
    first = c.next(lambda f: isinstance(f.msg, Samples)).msg
    assert first.first_seq == 0
    c.send_bytes(vector_bytes("heartbeat"))
    assert c.next(lambda f: isinstance(f.msg, Status) and f.msg.state == State.STREAMING)
    c.send_bytes(vector_bytes("stop_stream"))
    assert c.next(is_reply).msg == Ack(SERIAL["stop_stream"]["seq"], SERIAL["stop_stream"]["type"])
    c.close()


def test_can_vectors_exchange(can_bench, scene_path):
    c = can_bench.client()

    def raw_reply() -> can.Message:
        return c.next_raw({0x20, 0x21})  # ACK, NAK

    def send_vec(name):
        v = CAN_VEC[name]
        c.send_frame(int(v["id"]), bytes.fromhex(v["data"]))

    send_vec("hello")
    info = c.next(lambda f: isinstance(f.msg, Info)).msg
    assert info == Info(CAN_VEC["hello"]["seq"], reference_rows(scene_path, 0)[1])
    send_vec("set_speed")
    ack = raw_reply()
    assert (ack.arbitration_id, bytes(ack.data).hex()) == (int(CAN_VEC["ack"]["id"]), CAN_VEC["ack"]["data"])
    # the same command with 250 rad/s, past the limit: the rig's NAK is the NAK vector, bit for bit
    c.send_frame(0x011, struct.pack("<Hhhh", 8, 25000, 0, 0))
    nak = raw_reply()
    assert (nak.arbitration_id, bytes(nak.data).hex()) == (int(CAN_VEC["nak"]["id"]), CAN_VEC["nak"]["data"])
    send_vec("start_stream")
    ack = raw_reply()
    assert bytes(ack.data) == struct.pack("<HB", CAN_VEC["start_stream"]["seq"], 3)
    assert c.next(lambda f: isinstance(f.msg, Samples)).msg.first_seq == 0
    send_vec("heartbeat")
    assert c.next(lambda f: isinstance(f.msg, Status) and f.msg.state == State.STREAMING)
    send_vec("stop_stream")
    ack = raw_reply()
    assert bytes(ack.data) == struct.pack("<HB", CAN_VEC["stop_stream"]["seq"], 4)
    c.close()


def test_speed_beyond_the_limit_sent_raw_is_naked(bench):
    c = bench.client()
    c.send(Hello())
    max_rate = c.next(is_reply).msg.rig.max_rate_rad_s
    seq = c.send(SetSpeed((0.0, max_rate + 10.0, 0.0)))
    nak = c.next(is_reply).msg
    assert isinstance(nak, Nak) and (nak.ack_seq, nak.code) == (seq, ErrorCode.SPEED_OUT_OF_RANGE)
    seq = c.send(SetSpeed((0.0, max_rate, 0.0)))
    assert c.next(is_reply).msg == Ack(seq, 2)
    c.send(SetSpeed((0.0, 0.0, 0.0)))
    c.next(is_reply)
    c.close()
    commanded = [e["detail"]["disc_rates_rad_s"] for e in bench.summary()["events"]
                 if e["what"] == "command" and e["detail"]["type"] == "SetSpeed"]
    assert commanded == [[0.0, max_rate + 10.0, 0.0], [0.0, max_rate, 0.0], [0.0, 0.0, 0.0]]


def test_watchdog_stops_discs_and_stream_and_status_says_why(bench):
    c = bench.client()
    c.send(Hello())
    c.next(is_reply)
    c.send(SetSpeed((50.0, 60.0, 70.0)))
    c.next(is_reply)
    c.send(StartStream())
    c.next(is_reply)  # from here on the host says nothing
    st = c.next(lambda f: isinstance(f.msg, Status) and f.msg.state == State.FAULT).msg
    assert st.fault_flags & Fault.WATCHDOG
    if bench.kind in ("pty", "tcp"):  # STATUS on CAN has no reason text, only the flags
        assert st.reason.startswith("watchdog")
    c.send(Heartbeat())  # the rig still answers, and stays in FAULT until HELLO
    assert c.next(lambda f: isinstance(f.msg, Status)).msg.state == State.FAULT
    c.close()
    s = bench.summary()
    assert s["discs_stopped"]
    events = s["events"]
    trip = next(e for e in events if e["what"] == "watchdog")
    last_cmd = [e for e in events if e["what"] == "command" and e["t_wall_s"] < trip["t_wall_s"]][-1]
    assert last_cmd["detail"]["type"] == "StartStream"
    assert trip["t_wall_s"] - last_cmd["t_wall_s"] >= 0.5 - 1e-3  # never early


def test_host_loss_stops_discs_and_a_new_client_starts_afresh(bench):
    c = bench.client()
    c.send(Hello())
    c.next(is_reply)
    c.send(SetSpeed((50.0, 50.0, 50.0)))
    c.next(is_reply)
    c.send(StartStream())
    c.next(lambda f: isinstance(f.msg, Samples))
    bench.thread.emulator.link_ended.clear()
    c.close()  # gone while spinning and streaming
    assert bench.thread.emulator.link_ended.wait(REPLY_TIMEOUT_S)  # a pty reopened at once would be the same link

    c2 = bench.client()
    c2.send(Hello())
    assert isinstance(c2.next(is_reply).msg, Info)
    c2.send(Heartbeat())
    st = c2.next(lambda f: isinstance(f.msg, Status)).msg
    assert st.state not in (State.FAULT, State.STREAMING) and st.fault_flags == 0
    c2.close()
    s = bench.summary()
    lost = next(e for e in s["events"] if e["what"] == "link closed")
    assert lost["detail"] == {**lost["detail"], "target_rates_rad_s": [50.0, 50.0, 50.0], "streaming": True}
    assert [e["what"] for e in s["events"]].count("link up") == 2
    assert s["discs_stopped"] and not any(e["what"] == "watchdog" for e in s["events"])
