"""Host side of the wire: the `Rig` interface and its serial and CAN implementations."""
from drivers.base import HEARTBEAT_PERIOD_S, Rig, RigEvent, RigStats
from drivers.open import open_rig, parse_can_spec

__all__ = ["HEARTBEAT_PERIOD_S", "Rig", "RigEvent", "RigStats", "open_rig", "parse_can_spec"]
