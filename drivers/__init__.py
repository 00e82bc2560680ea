"""Host side of the wire: the `Rig` interface and its serial and CAN implementations."""
from drivers.base import GOOD_COUNTERS, HEARTBEAT_PERIOD_S, Rig, RigEvent, RigStats
from drivers.open import open_rig, parse_can_spec

__all__ = ["GOOD_COUNTERS", "HEARTBEAT_PERIOD_S", "Rig", "RigEvent", "RigStats", "open_rig", "parse_can_spec"]
