"""Putting an emulator together (Simulator, transport, wire) and running it on a thread for
in-process use: `EmulatorThread`, and `VirtualRig` on a python-can virtual channel."""
from __future__ import annotations

import threading
from typing import Callable

from mock_hw.model import Simulator
from wire.links import CAN, LinkKind, link_kind, resolve

from .emulator import Emulator, EmulatorConfig
from .transports.base import Transport
from .wire import Wire
from .wire_limits import check_fits_wire


def make_transport(kind: str | LinkKind, address: str | None = None) -> tuple[Transport, Callable[[], Wire]]:
    """The transport of link kind `kind` (a `wire.links.LinkKind` or the name of one in
    LINK_KINDS) and the wire it speaks. `address`: for a kind that takes one (tcp: HOST:PORT,
    default 127.0.0.1:0, a free port; virtual: the channel name, required); unused otherwise."""
    link = link_kind(kind) if isinstance(kind, str) else kind
    server = resolve(link.server)
    if link.address is None:
        transport = server()
    elif address or link.default_address:
        transport = server(address or link.default_address)
    else:
        raise ValueError(f"the {link.name} transport needs an address ({link.address})")
    wire = resolve(link.carrier.wire)
    return transport, lambda: wire(link.framing)


def make_emulator(scene, kind: str | LinkKind, address: str | None = None, config: EmulatorConfig = EmulatorConfig(),
                  *, unbounded: bool = False, on_new_url: Callable[[str], None] = lambda url: None) -> Emulator:
    """A ready emulator of `scene` on a new transport of `kind` (see make_transport).
    `unbounded`: the model runs past the scene's duration (otherwise the stream ends there).
    SceneError if the link cannot carry what the scene's rig reports or streams."""
    link = link_kind(kind) if isinstance(kind, str) else kind
    sim = Simulator(scene, unbounded=unbounded)
    check_fits_wire(scene, sim.rig_info(), can=link.carrier is CAN)
    transport, wire = make_transport(link, address)
    return Emulator(sim, scene, transport, wire, config, on_new_url=on_new_url)


class EmulatorThread:
    """An emulator serving on a daemon thread; `stop()` (or leaving the `with`) stops the discs,
    ends the thread and closes the transport. Read `emulator` only after `stop()`, or through
    what the host receives."""

    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator
        self.url = emulator.transport.url
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"rig-emulator {self.url}", daemon=True)

    def _run(self) -> None:
        try:
            self.emulator.serve(self._stop)
        except BaseException as exc:  # re-raised in stop(), so a test sees the emulator's failure
            self._error = exc

    def start(self) -> "EmulatorThread":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self.emulator.transport.close()
        if self._error is not None:
            raise self._error

    def __enter__(self) -> "EmulatorThread":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def virtual_rig(scene, channel: str, config: EmulatorConfig = EmulatorConfig(), *,
                unbounded: bool = False, fd: bool = False) -> EmulatorThread:
    """The emulator on python-can `virtual` channel `channel` (in this process), its rows as
    classic frames or with `fd` as CAN FD frames; not started. A host opens
    `can.Bus(interface="virtual", channel=channel)` on the same channel (`fd=True` for FD)."""
    return EmulatorThread(make_emulator(scene, "virtual-fd" if fd else "virtual", channel, config, unbounded=unbounded))
