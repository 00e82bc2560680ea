"""`drivers.slcan.SlcanBus`, python-can's slcan interface reading every byte waiting: frames come
out whole and in order however the lines are cut across reads, a burst is read in a few calls
(not one per byte), error replies (BEL) still end a line, and a data bit rate selects CAN FD."""
from __future__ import annotations

import os
import tty

import pytest
from can import CanProtocol

from drivers.slcan import SlcanBus


@pytest.fixture
def adapter():
    """(master fd, slave path): the test plays the adapter on the master side."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    yield master, path
    os.close(slave)
    os.close(master)


def _frame_line(i: int) -> bytes:
    return f"t{0x100 + i % 4:03X}8{i & 0xFFFF:04X}{(7 * i) & 0xFFFFFFFF:08X}AABB\r".encode()


def _drain(master: int) -> bytes:
    os.set_blocking(master, False)
    try:
        return os.read(master, 4096)
    except BlockingIOError:
        return b""
    finally:
        os.set_blocking(master, True)


def test_frames_split_anywhere_come_out_whole_and_in_order(adapter):
    master, path = adapter
    bus = SlcanBus(path, bitrate=1_000_000, sleep_after_open=0)
    try:
        _drain(master)
        blob = b"".join(_frame_line(i) for i in range(5)) + b"\a" + _frame_line(5)
        os.write(master, blob[:7])  # a line cut inside its id
        assert bus.recv(0) is None
        os.write(master, blob[7:30])
        got = [bus.recv(2.0)]
        os.write(master, blob[30:])
        while (m := bus.recv(0.5)) is not None:
            got.append(m)
    finally:
        bus.shutdown()
    assert [m.arbitration_id for m in got] == [0x100, 0x101, 0x102, 0x103, 0x100, 0x101]  # the BEL line is no frame
    assert [bytes(m.data[:2]) for m in got] == [i.to_bytes(2, "big") for i in range(6)]


def test_a_burst_is_read_in_a_few_calls_not_byte_by_byte(adapter):
    master, path = adapter
    bus = SlcanBus(path, bitrate=1_000_000, sleep_after_open=0)
    calls = []
    port_read = bus.serialPortOrig.read

    def counting_read(n=1):
        calls.append(n)
        return port_read(n)

    bus.serialPortOrig.read = counting_read
    n = 150  # one pty buffer's worth (~4 KB): written at once, read as it is
    try:
        os.write(master, b"".join(_frame_line(i) for i in range(n)))
        got = []
        while len(got) < n and (m := bus.recv(2.0)) is not None:
            got.append(m)
    finally:
        bus.shutdown()
    assert len(got) == n
    assert [int.from_bytes(m.data[:2], "big") for m in got] == list(range(n))
    assert len(calls) < n // 10, f"{len(calls)} reads for {n} frames"


def test_a_data_bit_rate_opens_can_fd(adapter):
    master, path = adapter
    bus = SlcanBus(path, bitrate=1_000_000, data_bitrate=2_000_000, sleep_after_open=0)
    try:
        sent = _drain(master)
        assert bus.protocol == CanProtocol.CAN_FD
    finally:
        bus.shutdown()
    assert b"S8\rY2\rO\r" in sent
