"""The estimator output type: a time series of body acceleration and rate estimates."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Estimates:
    """M estimates. Quantities that are not estimated, or not valid, are NaN."""

    t_s: np.ndarray
    """(M,) float64: the instant each estimate refers to (mean time of the samples used)."""
    accel_m_s2: np.ndarray
    """(M, 3) float64: body specific force along body X, Y, Z."""
    omega_rad_s: np.ndarray
    """(M, 3) float64: body rate about X, Y, Z; NaN where not estimated."""
    valid: np.ndarray
    """(M,) bool: True when every quantity the estimator was configured to give is there."""
    reason: np.ndarray
    """(M,) uint32: `estimator.flags.Invalid` bits explaining every NaN or excluded input."""
    dc_m_s2: np.ndarray | None = None
    """(M, 3) float64: DC level of each disc's reading (discs about X, Y, Z), NaN where unknown."""

    def __post_init__(self) -> None:
        m = len(self.t_s)
        if self.dc_m_s2 is None:
            object.__setattr__(self, "dc_m_s2", np.full((m, 3), np.nan))
        for name, shape in (("accel_m_s2", (m, 3)), ("omega_rad_s", (m, 3)), ("valid", (m,)),
                            ("reason", (m,)), ("dc_m_s2", (m, 3))):
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"Estimates.{name} has shape {got}, expected {shape}")

    def __len__(self) -> int:
        return len(self.t_s)

    @staticmethod
    def empty() -> "Estimates":
        z = np.empty((0, 3))
        return Estimates(np.empty(0), z, z.copy(), np.empty(0, bool), np.empty(0, np.uint32), z.copy())

    @staticmethod
    def concat(parts: list["Estimates"]) -> "Estimates":
        """All estimates of `parts` in order."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return Estimates.empty()
        return Estimates(*(np.concatenate([getattr(p, f) for p in parts])
                           for f in ("t_s", "accel_m_s2", "omega_rad_s", "valid", "reason", "dc_m_s2")))

    def select(self, mask: np.ndarray) -> "Estimates":
        """The estimates where `mask` (bool or index array) selects."""
        return Estimates(self.t_s[mask], self.accel_m_s2[mask], self.omega_rad_s[mask],
                         self.valid[mask], self.reason[mask], self.dc_m_s2[mask])
