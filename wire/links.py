"""The link kinds, one table for both ends of the wire: what a link carries, which host driver
opens it, which emulator transport serves it, with what framing, and how `rig mock` offers it
(docs/architecture.md, "Adding a transport").

The code on each end is named "module:attribute" and imported only by that end (`resolve`), so
the host drivers never load the emulator and the emulator never loads the drivers.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

from .framing import COBS_CRC, ByteFraming


def resolve(ref: str):
    """The object a "module:attribute" reference names (imported now)."""
    module, _, attribute = ref.partition(":")
    return getattr(importlib.import_module(module), attribute)


@dataclass(frozen=True)
class Carrier:
    """What a link carries, and the code on each end that speaks it."""

    name: str
    prefix: str
    """How a host's link spec starts ("can:"); "" matches every other spec."""
    driver: str
    """Host side: `driver(spec, **kwargs) -> drivers.Rig`."""
    wire: str
    """Emulator side: the `mock_hw.wire.Wire` class (a byte link's is built with its framing)."""


BYTES = Carrier("bytes", "", driver="drivers.serial_rig:SerialRig", wire="mock_hw.wire:SerialWire")
"""Byte streams (a device or pty path, any pyserial URL such as socket://HOST:PORT), framed by a
`ByteFraming`."""
CAN = Carrier("can", "can:", driver="drivers.open:open_can", wire="mock_hw.wire:CanWire")
"""Classic CAN through python-can (`can:INTERFACE:CHANNEL`), in the CAN mapping."""
CARRIERS = (CAN, BYTES)
"""In the order a spec is matched against their prefixes."""


def carrier_of(spec: str) -> Carrier:
    """The carrier of a host's link spec."""
    return next(c for c in CARRIERS if spec.startswith(c.prefix))


@dataclass(frozen=True)
class LinkKind:
    """One way to reach an emulated rig, and how a host names it once it is served."""

    name: str
    carrier: Carrier
    server: str
    """Emulator side: `server()`, or `server(address)` for a kind that takes an address: the
    `mock_hw.transports` Transport."""
    host_spec: str = "{url}"
    """What a host opens (`open_rig`), from the transport's `url`."""
    framing: ByteFraming | None = COBS_CRC
    """The framing on a byte link; None on CAN (the CAN mapping)."""
    option: str | None = None
    """`rig mock`'s option for it; None: served in-process only."""
    help: str = ""
    address: str | None = None
    """What address it takes (a metavar: HOST:PORT, CHANNEL); None: none."""
    default_address: str | None = None
    """The address when none is given; None (with `address`): one must be given."""
    pty: bool = False
    """Served on a pseudo-terminal, so `rig mock --link PATH` may name it."""


LINK_KINDS = (
    LinkKind("pty", BYTES, "mock_hw.transports.pty:PtyTransport", option="--pty", pty=True,
             help="serial protocol on a pseudo-terminal (default); prints its path"),
    LinkKind("tcp", BYTES, "mock_hw.transports.tcp:listen", option="--tcp", address="HOST:PORT",
             default_address="127.0.0.1:0",
             help="serial protocol on a TCP port (default 127.0.0.1:0, a free port); prints the socket:// URL"),
    LinkKind("slcan-pty", CAN, "mock_hw.transports.slcan:SlcanPtyTransport", framing=None,
             host_spec="can:slcan:{url}?sleep_after_open=0", option="--slcan-pty", pty=True,
             help="CAN mapping through an emulated slcan adapter on a pty; prints its path"),
    LinkKind("virtual", CAN, "mock_hw.transports.virtual:VirtualTransport", framing=None,
             host_spec="can:virtual:{url}", address="CHANNEL"),
)
DEFAULT_LINK = "pty"
"""What `rig mock` serves without a link option."""


def link_kind(name: str) -> LinkKind:
    """The link kind called `name`; ValueError for an unknown one."""
    for kind in LINK_KINDS:
        if kind.name == name:
            return kind
    raise ValueError(f"unknown transport {name!r} (known: {', '.join(k.name for k in LINK_KINDS)})")
