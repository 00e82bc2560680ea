"""`open_rig(spec)`: a rig from a one-string link description (the `--port` of `rig acquire`)."""
from __future__ import annotations

from urllib.parse import parse_qsl

from drivers.base import Rig
from rigcore.errors import LinkError
from wire.links import CAN, carrier_of, resolve


def _value(text: str):
    """A query value as bool, int, float or str."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def parse_can_spec(spec: str) -> tuple[str, str, dict]:
    """`can:INTERFACE:CHANNEL[?key=value&...]` -> (interface, channel, keyword arguments)."""
    body, _, query = spec[len(CAN.prefix):].partition("?")
    interface, sep, channel = body.partition(":")
    if not sep or not interface or not channel:
        raise LinkError(f"{spec}: a CAN link is can:INTERFACE:CHANNEL, e.g. can:socketcan:can0")
    return interface, channel, {k: _value(v) for k, v in parse_qsl(query, keep_blank_values=True)}


def open_can(spec: str, **kwargs) -> Rig:
    """The CAN carrier's driver: `CanRig` on the bus a `can:` spec names."""
    from drivers.can_rig import CanRig

    interface, channel, bus_kwargs = parse_can_spec(spec)
    return CanRig(interface, channel, **{**bus_kwargs, **kwargs})


def open_rig(spec: str, **kwargs) -> Rig:
    """Open the rig behind `spec`, with the driver of its carrier (`wire.links`):

    - `can:INTERFACE:CHANNEL[?key=value&...]`: python-can (`can:virtual:rig`,
      `can:socketcan:can0`, `can:slcan:/dev/ttyACM0?sleep_after_open=0`); query keys go to
      `can.Bus` (values become bool/int/float where they parse);
    - anything else: a pyserial URL or path (`/dev/ttyACM0`, `/dev/pts/5`, `socket://host:port`).

    `kwargs` go to the driver (`reply_timeout_s`, `retries`, `heartbeat_period_s`, and
    `baudrate` and `framing` (a `wire.ByteFraming`, default COBS_CRC) for serial or `bitrate` for
    CAN). Raises LinkError (one line) for a port that does not exist or is busy."""
    return resolve(carrier_of(spec).driver)(spec, **kwargs)
