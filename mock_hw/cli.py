"""`rig mock`: serve an emulated rig for a scene on a pty, a TCP port or an slcan pty.

Prints what a client should open, alone on the first line of stdout, then serves until SIGINT
or SIGTERM (docs/mock.md)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import sys
import threading
from pathlib import Path

from rigcore.config import field_argument, positive
from rigcore.errors import UserError
from wire.links import BYTE_FRAMINGS, BYTES, DEFAULT_LINK, LINK_KINDS, LinkKind, byte_framing, link_kind

from .emulator import EmulatorConfig
from .faults import FaultConfig
from .firmware import WATCHDOG_S
from .scenes import load_mock_scene
from .serve import make_emulator

HELP = "serve an emulated rig (firmware + sensor model) on a pty, TCP port or slcan pty"

OPTION_OF_KEY = {
    "bit_error_rate": "--bit-error-rate", "drop_rate": "--drop-rate", "duplicate_rate": "--duplicate-rate",
    "stall_at_s": "--stall-at", "stall_ms": "--stall-ms", "reboot_at_s": "--reboot-at",
    "reboot_to": "--reboot-to", "disconnect_at_s": "--disconnect-at", "seed": "--fault-seed",
}
"""FaultConfig key -> the option that sets it (the scene's [faults] table uses the keys)."""
SERVED = [k for k in LINK_KINDS if k.option is not None]
"""The link kinds `rig mock` offers, one option each."""
PTY_OPTIONS = [k.option for k in SERVED if k.pty]
"""The options whose pty `--link` may name."""


def _fault_option(key: str):
    """The argparse type of the option that sets the FaultConfig field `key`: its type and bound."""
    return field_argument(FaultConfig, key)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", type=Path, required=True, metavar="S.toml", help="scene TOML file")
    link = p.add_mutually_exclusive_group()
    for kind in SERVED:
        if kind.address is None:
            link.add_argument(kind.option, dest="transport", action="store_const", const=kind.name, help=kind.help)
        else:
            link.add_argument(kind.option, dest=_dest(kind), metavar=kind.address, help=kind.help,
                              **({"nargs": "?", "const": kind.default_address} if kind.default_address else {}))
    p.add_argument("--framing", choices=[f.name for f in BYTE_FRAMINGS],
                   help="byte framing on --pty or --tcp (default cobs-crc; rs-fec: Reed-Solomon protected "
                        "frames for a line with bit errors, docs/protocol.md)")
    p.add_argument("--link", type=Path, metavar="PATH",
                   help=f"with {' or '.join(PTY_OPTIONS)}: a symlink PATH to the pty, kept pointing at the "
                        "current one and removed on exit; PATH is printed instead of the pty")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--realtime", dest="fast", action="store_false",
                      help="model clock follows the wall clock (default)")
    mode.add_argument("--fast", dest="fast", action="store_true",
                      help="as fast as the link carries; the model clock stands still unless streaming")
    p.add_argument("--seed", type=int, metavar="N", help="override the scene's seed")
    p.add_argument("--duration", type=positive, metavar="S",
                   help="end the stream at model time S (default: run on past the scene's duration_s, "
                        "except for a replay, which ends with the scene)")
    p.add_argument("--batch-ms", type=positive, default=5.0, metavar="MS",
                   help="time span of one SAMPLES message, and the real-time pacing period (default 5)")
    p.add_argument("--watchdog-ms", type=positive, default=WATCHDOG_S * 1000.0, metavar="MS",
                   help=f"stop the discs and the stream after this long without a host frame (default "
                        f"{WATCHDOG_S * 1000:g}, the rig's; longer gives a loaded test machine room)")
    f = p.add_argument_group("fault injection (override the scene's [faults] table)")
    f.add_argument("--bit-error-rate", type=_fault_option("bit_error_rate"), metavar="P",
                   help="per byte of outgoing frames")
    f.add_argument("--drop-rate", type=_fault_option("drop_rate"), metavar="P", help="per outgoing frame")
    f.add_argument("--duplicate-rate", type=_fault_option("duplicate_rate"), metavar="P", help="per outgoing frame")
    f.add_argument("--stall-at", dest="stall_at_s", type=_fault_option("stall_at_s"), metavar="S",
                   help="stop sending at model time S ...")
    f.add_argument("--stall-ms", type=positive, metavar="N", help="... for N ms")
    f.add_argument("--reboot-at", dest="reboot_at_s", type=_fault_option("reboot_at_s"), metavar="S",
                   help="reboot at model time S (sequence and device clock restart)")
    f.add_argument("--reboot-to", choices=("idle", "streaming"), help="state after the reboot (default idle)")
    f.add_argument("--disconnect-at", dest="disconnect_at_s", type=_fault_option("disconnect_at_s"), metavar="S",
                   help="close the link at model time S")
    f.add_argument("--fault-seed", type=int, metavar="N",
                   help="seed of the injected faults (default: the scene's seed)")
    f.add_argument("--fault-log", type=Path, metavar="PATH",
                   help="write the injected-fault counters, final state and event log as JSON on exit")
    p.set_defaults(transport=DEFAULT_LINK, fast=False)


def _dest(kind: LinkKind) -> str:
    """The attribute that holds the address given to a kind's option."""
    return kind.option.lstrip("-").replace("-", "_")


def _link(args: argparse.Namespace) -> tuple[LinkKind, str | None]:
    """The link kind asked for, and the address given with it."""
    for kind in SERVED:
        if kind.address is not None and getattr(args, _dest(kind)) is not None:
            return kind, getattr(args, _dest(kind))
    return link_kind(args.transport), None


def _faults(scene_faults: FaultConfig, args: argparse.Namespace) -> FaultConfig:
    merged = scene_faults.with_overrides(
        bit_error_rate=args.bit_error_rate, drop_rate=args.drop_rate, duplicate_rate=args.duplicate_rate,
        stall_at_s=args.stall_at_s, stall_ms=args.stall_ms, reboot_at_s=args.reboot_at_s,
        reboot_to=args.reboot_to, disconnect_at_s=args.disconnect_at_s, seed=args.fault_seed)
    return merged.validated(lambda key: OPTION_OF_KEY[key])


def _announce(url: str) -> None:
    print(url, flush=True)


class PtyLink:
    """A stable name for the emulator's pty, as udev gives a real adapter one: a host that
    reopens the name after the rig is gone finds nothing, never a pty another program got
    with the same number."""

    def __init__(self, path: Path) -> None:
        if path.is_symlink() or path.exists():
            raise UserError(f"--link: {path} already exists (another rig mock may be using it; if not, remove it)")
        if not path.parent.is_dir():
            raise UserError(f"--link: folder {path.parent} does not exist")
        self.path = path
        self._target: str | None = None

    def announce(self, pty_path: str) -> None:
        """Points the link at `pty_path` atomically (a new symlink renamed over the old one),
        then prints the link's path: each stdout line is what to open from then on."""
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}")
        os.symlink(pty_path, tmp)
        os.replace(tmp, self.path)
        self._target = pty_path
        _announce(str(self.path))

    def remove(self) -> None:
        """Removes the link if it is still the one this process made."""
        if self._target is not None and self.path.is_symlink() and os.readlink(self.path) == self._target:
            self.path.unlink()


def run(args: argparse.Namespace) -> int:
    scene, scene_faults = load_mock_scene(args.scene)
    scene = scene.with_overrides(duration_s=args.duration, seed=args.seed)
    config = EmulatorConfig(realtime=not args.fast, batch_s=args.batch_ms / 1000.0,
                            faults=_faults(scene_faults, args), watchdog_s=args.watchdog_ms / 1000.0)
    kind, address = _link(args)
    if args.framing is not None:
        if kind.carrier is not BYTES:
            byte_links = ", ".join(k.option for k in SERVED if k.carrier is BYTES)
            raise UserError(f"--framing applies to byte links ({byte_links}), "
                            f"not {kind.option}")
        kind = dataclasses.replace(kind, framing=byte_framing(args.framing))
    if args.fault_log is not None:
        check_fault_log(args.fault_log)
    if args.link is not None and not kind.pty:
        raise UserError(f"--link applies to {' and '.join(PTY_OPTIONS)}, not {kind.option}")
    link = PtyLink(args.link) if args.link is not None else None
    unbounded = args.duration is None and scene.motion.kind != "replay"  # a replay ends with its file
    announce = _announce if link is None else link.announce
    emulator = make_emulator(scene, kind, address, config, unbounded=unbounded, on_new_url=announce)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        announce(emulator.transport.url)
        emulator.serve(stop)
    finally:
        if link is not None:
            link.remove()
        emulator.transport.close()
        for s, h in previous.items():
            signal.signal(s, h)
        summary = emulator.summary()
        print(_summary_line(summary), file=sys.stderr, flush=True)
        if args.fault_log is not None:
            try:
                args.fault_log.write_text(json.dumps(summary, indent=1) + "\n")
            except OSError as exc:
                raise UserError(f"--fault-log {args.fault_log}: cannot write ({exc.strerror or exc})") from None
    return 0


def check_fault_log(path: Path) -> None:
    """Refuse a --fault-log path that cannot be a file before serving (it is written at the end)."""
    if path.is_dir():
        raise UserError(f"--fault-log {path}: is a directory")
    if not path.parent.is_dir():
        raise UserError(f"--fault-log {path}: folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise UserError(f"--fault-log {path}: cannot write in folder {path.parent}")


def _summary_line(s: dict) -> str:
    inj = s["injected"]
    counts = ", ".join(f"{k}={inj[k]}" for k in ("frames_dropped", "frames_duplicated", "frames_corrupted",
                                                  "bits_flipped", "stalls", "reboots", "disconnects"))
    return (f"rig mock: {s['rows_sent']} rows sent to {s['clients']} client(s), {s['rows_overrun']} overrun; "
            f"injected {counts}; at the end: {_final_state(s)}")


def _final_state(s: dict) -> str:
    """The discs as the emulator leaves them: commanded to 0 (and still turning down, if so), or
    not; and a latched fault. (The state SPINNING_UP means only "not at the target yet".)"""
    turning = max(abs(r) for r in s["measured_rad_s"])
    if not s["discs_stopped"]:
        text = f"discs spinning (targets {', '.join(f'{r:g}' for r in s['target_rates_rad_s'])} rad/s)"
    elif turning > 0:
        text = f"discs stopped (commanded to 0 rad/s; still turning down from {turning:.1f} rad/s)"
    else:
        text = "discs stopped"
    return text + (f", FAULT: {s['reason']}" if s["state"] == "FAULT" else "")
