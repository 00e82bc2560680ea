"""The table of link kinds (`wire.links`): every row resolves on both ends, `rig mock` offers the
kinds that have an option, each end loads only its own side, and a byte framing is a parameter:
a framing other than COBS/CRC carries the whole protocol between the driver and the emulator."""
from __future__ import annotations

import dataclasses
import json
import struct
import subprocess
import sys

import pytest

from drivers import open_rig
from drivers.base import Rig
from mock_hw.transports.base import Transport
from mock_hw.wire import Wire
from mock_support import REPO, reference_rows, scene_table, served, write_scene
from rigcore.errors import ProtocolError
from wire import DELIMITER, ByteFraming, Frame, Message, decode_frame, encode
from wire.links import BYTES, CAN, CARRIERS, LINK_KINDS, carrier_of, link_kind, resolve


@pytest.mark.parametrize("kind", LINK_KINDS, ids=lambda k: k.name)
def test_every_kind_names_a_server_and_a_carrier_that_exist(kind):
    assert issubclass(resolve(kind.carrier.wire), Wire)
    assert callable(resolve(kind.carrier.driver)) and callable(resolve(kind.server))
    assert (kind.framing is None) == (kind.carrier is CAN)
    assert carrier_of(kind.host_spec.format(url="/dev/pts/9")) is kind.carrier
    assert kind.option is not None or kind.address is not None  # in-process kinds are told where
    assert link_kind(kind.name) is kind


def test_host_specs_go_to_their_carrier():
    assert [c.prefix for c in CARRIERS][-1] == ""  # the catch-all is tried last
    assert carrier_of("can:socketcan:can0") is CAN
    for spec in ("/dev/ttyACM0", "socket://127.0.0.1:5000", "rfc2217://host:1", "can0"):
        assert carrier_of(spec) is BYTES
    assert issubclass(resolve(BYTES.driver), Rig)
    with pytest.raises(ValueError, match="unknown transport 'carrier-pigeon'"):
        link_kind("carrier-pigeon")


def test_rig_mock_offers_each_kind_with_an_option(capsys):
    from daq.cli import main

    with pytest.raises(SystemExit):
        main(["mock", "--help"])
    help_text = capsys.readouterr().out
    for kind in LINK_KINDS:
        if kind.option is not None:
            assert kind.option in help_text


def _modules_loaded(code: str) -> list[str]:
    """The project modules a fresh interpreter has loaded after running `code`."""
    script = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_each_end_loads_only_its_own_side():
    serving = _modules_loaded(
        "from wire.links import LINK_KINDS\n"
        "from mock_hw.serve import make_transport\n"
        "for kind in LINK_KINDS:\n"
        "    transport, wire = make_transport(kind, None if kind.default_address else 'layers')\n"
        "    wire(); transport.close()")
    assert "mock_hw.transports.virtual" in serving
    assert not [m for m in serving if m.split(".")[0] in ("drivers", "daq", "estimator", "bench")]
    opening = _modules_loaded(
        "from wire.links import CARRIERS, resolve\n"
        "import drivers.can_rig\n"
        "for c in CARRIERS: resolve(c.driver)")
    assert "drivers.can_rig" in opening and "drivers.serial_rig" in opening
    assert not [m for m in opening if m.split(".")[0] in ("mock_hw", "daq", "estimator", "bench")]


LENGTH = struct.Struct("<H")


class LengthPrefixedDecoder:
    """Frames as u16 length + the COBS/CRC frame without its delimiter: a framing with no
    delimiter at all, so nothing of COBS_CRC's stream handling can carry it."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames_ok = self.bad_frames = 0
        self.rejected: list = []

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out = []
        while len(self._buf) >= LENGTH.size:
            (n,) = LENGTH.unpack_from(self._buf)
            if len(self._buf) < LENGTH.size + n:
                break
            chunk = bytes(self._buf[LENGTH.size:LENGTH.size + n])
            del self._buf[:LENGTH.size + n]
            try:
                out.append(decode_frame(chunk))
                self.frames_ok += 1
            except ProtocolError:
                self.bad_frames += 1
        return out

    def counters(self) -> dict[str, int]:
        return {"frames_ok": self.frames_ok, "bad_frames": self.bad_frames}


def _length_prefixed(msg: Message, seq: int) -> bytes:
    body = encode(msg, seq)[:-len(DELIMITER)]
    return LENGTH.pack(len(body)) + body


LENGTH_PREFIXED = ByteFraming("length-prefixed", _length_prefixed, LengthPrefixedDecoder, b"")


def test_another_byte_framing_carries_the_protocol_end_to_end(tmp_path):
    """The pty kind with the framing swapped on both ends: identify and stream every row."""
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=250.0))
    kind = dataclasses.replace(link_kind("pty"), name="pty-length-prefixed", framing=LENGTH_PREFIXED, option=None)
    with served(kind, scene, tmp_path, "") as (spec, summary):
        with open_rig(spec, framing=LENGTH_PREFIXED) as rig:
            assert rig.identify() == reference_rows(scene, 0)[1]
            rig.start_stream()
            n = 0
            for batch in rig.batches():
                n += len(batch)
                if n >= 500:
                    break
            rig.stop_stream()
            stats = rig.stats
        final = summary()
    assert stats.gaps == 0 and stats.link["frames_ok"] > 10 and stats.link["bad_frames"] == 0
    assert final["discs_stopped"]


def test_a_transport_of_each_kind_is_a_transport():
    from mock_hw.serve import make_transport

    for kind in LINK_KINDS:
        transport, _ = make_transport(kind.name, None if kind.default_address else "test-links")
        try:
            assert isinstance(transport, Transport) and transport.url
        finally:
            transport.close()
