"""The links on their own: the emulated slcan adapter's ASCII command set (python-can's client
and raw bytes), one TCP client at a time with the next one served when it leaves, and the
--tcp address syntax."""
from __future__ import annotations

import pytest
import serial

from mock_hw.emulator import EmulatorConfig
from mock_hw.model import load_scene
from mock_hw.serve import EmulatorThread, make_emulator
from mock_hw.transports.tcp import parse_host_port
from mock_support import RawSerial, scene_table, slcan_bus, write_scene
from rigcore.errors import UserError
from wire import Hello, Info


@pytest.fixture(scope="module")
def scene_path(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("links") / "scene.toml", scene_table(odr_hz=500.0))


def serve(scene_path, kind: str) -> EmulatorThread:
    return EmulatorThread(make_emulator(load_scene(scene_path), kind, None, EmulatorConfig(realtime=False)))


def test_python_can_slcan_client_gets_version_and_serial_number(scene_path):
    with serve(scene_path, "slcan-pty") as emu:
        bus = slcan_bus(emu.url)
        try:
            assert bus.get_version(5.0) == (10, 13)
            assert bus.get_serial_number(5.0) == "RIG1"
        finally:
            bus.shutdown()


def replies(port: serial.Serial, command: bytes) -> bytes:
    """The adapter's answer to one command: bytes up to its '\\r' or '\\a' (rig frames skipped)."""
    port.write(command)
    line = b""
    while True:
        b = port.read(1)
        assert b, f"no answer to {command!r}"
        line += b
        if b in (b"\r", b"\a"):
            if line[:1] in (b"t", b"T"):  # a frame from the rig, not an answer
                line = b""
                continue
            return line


@pytest.mark.parametrize("script", [[
    (b"t0102AABB\r", b"\a"),        # a frame while the channel is closed
    (b"S8\r", b"\r"), (b"S\r", b"\a"), (b"\r", b"\r"),
    (b"O\r", b"\r"), (b"O\r", b"\a"),  # already open
    (b"S6\r", b"\a"),                # no bitrate change while open
    (b"t0102AABB\r", b"z\r"), (b"T000000101FF\r", b"Z\r"), (b"r0140\r", b"z\r"),
    (b"t01\r", b"\a"), (b"t0103AABB\r", b"\a"), (b"t8000\r", b"\a"),  # malformed: short, dlc, id
    (b"F\r", b"F00\r"), (b"Q\r", b"\a"),
    (b"C\r", b"\r"), (b"L\r", b"\r"), (b"t0100\r", b"\a"),  # listen-only: the host may not send
]])
def test_slcan_adapter_answers_each_command(scene_path, script):
    with serve(scene_path, "slcan-pty") as emu:
        port = serial.Serial(emu.url, timeout=5.0)
        try:
            for command, answer in script:
                assert replies(port, command) == answer, command
        finally:
            port.close()


def test_tcp_serves_one_client_at_a_time_and_the_next_when_it_leaves(scene_path):
    with serve(scene_path, "tcp") as emu:
        first = RawSerial(emu.url)
        first.send(Hello())
        assert isinstance(first.next(lambda f: isinstance(f.msg, Info)).msg, Info)
        second = RawSerial(emu.url)
        second.send(Hello())  # waits in its socket until the first client leaves
        first.close()
        assert isinstance(second.next(lambda f: isinstance(f.msg, Info)).msg, Info)
        second.close()
    assert emu.emulator.clients == 2


@pytest.mark.parametrize("text, expected", [("127.0.0.1:0", ("127.0.0.1", 0)), (":5000", ("127.0.0.1", 5000)),
                                            ("[::1]:7", ("::1", 7)), ("0.0.0.0:65535", ("0.0.0.0", 65535))])
def test_tcp_address_syntax(text, expected):
    assert parse_host_port(text) == expected


@pytest.mark.parametrize("text", ["localhost", "h:99999", "h:x", "h:-1"])
def test_bad_tcp_address_names_the_option(text):
    with pytest.raises(UserError, match="--tcp"):
        parse_host_port(text)
