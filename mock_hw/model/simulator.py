"""The rig model: a scene's motion, discs, encoders and accelerometers, sampled block by block.

Output depends only on the scene, its seed and the rate commands (with their model times), not on
how the caller chunks its requests: random draws are addressed by sample index, random-walk state
is carried, and sample instants come from chunk-independent clocks (sampling.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigcore.batch import SampleBatch
from rigcore.errors import RigRefused, SceneError
from rigcore.riginfo import RigInfo

from .accel_errors import AccelErrors
from .disc import DiscModel
from .kinematics import disc_sensor_force, point_force
from .motion import Motion
from .noise import (
    STREAM_DISC_NOISE,
    STREAM_DISC_WALK,
    STREAM_FIXED_NOISE,
    STREAM_FIXED_WALK,
    STREAM_JITTER,
    IndexedNormals,
)
from .sampling import QUARTER, FixedRateClock, QuarterTurnClock
from .scene import Scene
from .sources import make_motion

TWO_PI = 2.0 * math.pi
QUARTER_TURN_HORIZON_S = 60.0
"""Unbounded quarter-turn runs: next_block stops looking for crossings this far past model time."""


@dataclass(frozen=True)
class SimBlock:
    """What the rig measures, with the truth and the strapdown reference at the same instants."""

    samples: SampleBatch
    truth_accel_m_s2: np.ndarray
    """(N, 3) body specific force at the body origin at each sample timestamp."""
    truth_omega_rad_s: np.ndarray
    """(N, 3) body rate at each sample timestamp."""
    fixed_accel_m_s2: np.ndarray
    """(N, 3) the same accelerometers (errors, independent noise) fixed along body X, Y, Z."""

    def __len__(self) -> int:
        return len(self.samples)


class Simulator:
    """Generates a scene's samples in order. `unbounded=True` runs past the scene's duration;
    `motion` replaces the source the scene's [motion] describes (the benchmark's step test adds a
    step to a scene's own motion)."""

    def __init__(self, scene: Scene, *, unbounded: bool = False, motion: Motion | None = None):
        self.scene = scene
        self.unbounded = unbounded
        rig = scene.rig
        self._motion = make_motion(scene.motion, scene.seed) if motion is None else motion
        self._discs = [DiscModel(scene.discs[i], rig.disc_rates_rad_s[i],
                                 reversal_period_s=rig.spin_reversal_period_s,
                                 start_from_rest=rig.start_from_rest) for i in range(3)]
        self._radius = [d.radius_m for d in scene.discs]
        self._centre = [d.centre_m for d in scene.discs]
        self._offset_error = np.array([scene.discs[i].encoder_offset_rad - rig.encoder_offset_rad[i]
                                       for i in range(3)]).reshape(3, 1)
        self._errors = AccelErrors(scene.sensors, scene.temperature, scene.seed, STREAM_DISC_NOISE, STREAM_DISC_WALK)
        self._fixed_errors = AccelErrors(scene.sensors, scene.temperature, scene.seed, STREAM_FIXED_NOISE,
                                         STREAM_FIXED_WALK)
        self._jitter_s = np.array([s.jitter_s for s in scene.sensors]).reshape(3, 1)
        self._jitter = IndexedNormals(scene.seed, STREAM_JITTER)
        if rig.quarter_turn:
            self._clock: QuarterTurnClock | FixedRateClock = QuarterTurnClock(self._discs[0],
                                                                              float(self._offset_error[0, 0]))
        else:
            self._clock = FixedRateClock(rig.odr_hz)
        self._seq = 0
        self._now_s = 0.0
        self._scene_id = scene.identity()

    # --- state ------------------------------------------------------------------------------
    @property
    def seq(self) -> int:
        """Sequence number of the next sample (= samples generated so far)."""
        return self._seq

    @property
    def now_s(self) -> float:
        """Model time: the last sample's time, or the t_end_s of the last next_until if later."""
        return self._now_s

    @property
    def t_s(self) -> float:
        """Time of the next sample (quarter-turn: under the current commands; inf if none)."""
        if isinstance(self._clock, FixedRateClock):
            return self._seq / self._clock.rate_hz
        return self._clock.peek(self._limit())

    @property
    def done(self) -> bool:
        """The scene's duration is reached (never for an unbounded simulator)."""
        return not self.unbounded and self.t_s >= self.scene.duration_s

    def _limit(self) -> float:
        if self.unbounded:
            return self._now_s + QUARTER_TURN_HORIZON_S
        return self.scene.duration_s

    def rig_info(self) -> RigInfo:
        """The rig's NOMINAL properties (the true per-disc ones may differ)."""
        rig = self.scene.rig
        return RigInfo(
            serial_number=rig.serial_number, radius_m=rig.radius_m, centre_m=rig.centre_m,
            accel_lsb_m_s2=rig.accel_lsb_m_s2, accel_full_scale_m_s2=rig.accel_full_scale_m_s2,
            encoder_cpr=rig.encoder_cpr, odr_hz=rig.odr_hz, max_rate_rad_s=rig.max_rate_rad_s,
            extra={"sampling": "quarter-turn" if rig.quarter_turn else "fixed-rate",
                   "reference_disc": "x" if rig.quarter_turn else "",
                   "encoder_offset_rad": list(rig.encoder_offset_rad),
                   "disc_rates_rad_s": list(rig.disc_rates_rad_s),
                   "scene_id": self._scene_id},
        )

    # --- commands ---------------------------------------------------------------------------
    def set_target_rates(self, disc_rates_rad_s) -> None:
        """Command new target rates (rad/s, discs X, Y, Z) from model time now_s on."""
        rates = [float(r) for r in disc_rates_rad_s]
        if len(rates) != 3:
            raise ValueError(f"need 3 rates, got {len(rates)}")
        limit = self.scene.rig.max_rate_rad_s
        if any(not math.isfinite(r) or abs(r) > limit for r in rates):
            raise RigRefused(f"disc rates {rates} exceed the rig's limit of {limit:g} rad/s")
        for disc, r in zip(self._discs, rates):
            disc.command(self._now_s, r)
        if isinstance(self._clock, QuarterTurnClock):
            self._clock.restart(self._now_s)

    # --- sampling ---------------------------------------------------------------------------
    def next_block(self, n_rows: int) -> SimBlock:
        """The next n_rows samples (fewer once the scene's duration is reached)."""
        n_rows = int(n_rows)
        if isinstance(self._clock, FixedRateClock):
            if not self.unbounded:
                n_rows = max(0, min(n_rows, self._clock.count_before(self.scene.duration_s) - self._seq))
            block = self._compute(self._clock.times(self._seq, n_rows), grid=True)
        else:
            t, level = self._clock.next(n_rows, self._limit())
            block = self._compute(t, grid=False, level=level)
        return block

    def next_until(self, t_end_s: float) -> SimBlock:
        """All samples with time < t_end_s (and < the duration unless unbounded)."""
        t_stop = t_end_s if self.unbounded else min(t_end_s, self.scene.duration_s)
        if isinstance(self._clock, FixedRateClock):
            n = max(0, self._clock.count_before(t_stop) - self._seq)
            block = self._compute(self._clock.times(self._seq, n), grid=True)
        else:
            t, level = self._clock.until(t_stop)
            block = self._compute(t, grid=False, level=level)
        self._now_s = max(self._now_s, float(t_end_s))
        return block

    @np.errstate(over="ignore", invalid="ignore")  # an overflow is reported by _check_finite
    def _compute(self, t: np.ndarray, *, grid: bool, level: np.ndarray | None = None) -> SimBlock:
        n, first = t.size, self._seq
        rig = self.scene.rig
        at_stamp = self._motion.on_grid(first, n, rig.odr_hz) if grid else self._motion.at(t)
        spin_stamp = [d.at(t) for d in self._discs]
        jitter = np.any(self._jitter_s) and n > 0
        t_sample = t + self._jitter_s * self._jitter.take(first, n).T if jitter else t
        cross = self._errors.cross_axes
        f_u, f_t, f_n = np.empty((3, n)), np.empty((3, n)), np.empty((3, n))
        g_u, g_t, g_n = np.empty((3, n)), np.empty((3, n)), np.empty((3, n))
        for i in range(3):
            if jitter and self._jitter_s[i, 0] > 0:
                motion, spin = self._motion.at(t_sample[i]), self._discs[i].at(t_sample[i])
            else:
                motion, spin = at_stamp, spin_stamp[i]
            u, tan, nor = disc_sensor_force(i, motion, spin, self._radius[i], self._centre[i], cross_axes=cross)
            f_u[i] = u
            fc = point_force(motion, self._centre[i])
            g_u[i] = fc[i]
            if cross:
                f_t[i], f_n[i] = tan, nor
                g_t[i], g_n[i] = fc[(i + 1) % 3], fc[(i + 2) % 3]
        accel = self._errors.apply(first, t, t_sample, f_u, f_t, f_n)
        fixed = self._fixed_errors.apply(first, t, t_sample, g_u, g_t, g_n)
        theta = np.array([s.theta for s in spin_stamp]).reshape(3, n) - self._offset_error
        angle = self._encoder_angle(theta)
        if level is not None:
            angle[0] = (level % 4) * QUARTER
        rate = np.array([s.rate for s in spin_stamp]).reshape(3, n)
        self._check_finite(t, accel, fixed, angle, rate)
        seq = np.arange(first, first + n, dtype=np.int64)
        self._seq += n
        if n:
            self._now_s = max(self._now_s, float(t[-1]))
        batch = SampleBatch(t_s=t, accel_m_s2=np.ascontiguousarray(accel.T), angle_rad=np.ascontiguousarray(angle.T),
                            disc_rate_rad_s=np.ascontiguousarray(rate.T), seq=seq)
        return SimBlock(batch, np.ascontiguousarray(at_stamp.f0.T), np.ascontiguousarray(at_stamp.omega.T),
                        np.ascontiguousarray(fixed.T))

    def _check_finite(self, t: np.ndarray, *columns: np.ndarray) -> None:
        """A scene value beyond what the model can compute (an overflow) must not become NaN rows."""
        ok = np.isfinite(t)
        for c in columns:
            ok &= np.isfinite(c).all(axis=0)
        if not ok.all():
            i = int(np.argmin(ok))
            raise SceneError(f"{self.scene.path}: the model gave a non-finite reading at t = {t[i]:.6g} s "
                             "(a scene value too large or too small for it to compute)")

    def _encoder_angle(self, theta: np.ndarray) -> np.ndarray:
        """Measured angle in [0, 2 pi): wrapped, and rounded to the nearest whole count if quantised (the
        reported angle of a count is the centre of its interval, as on the wire)."""
        rig = self.scene.rig
        if rig.encoder_quantise:
            counts = np.rint(theta * (rig.encoder_cpr / TWO_PI))
            return np.mod(counts, rig.encoder_cpr) * (TWO_PI / rig.encoder_cpr)
        a = np.mod(theta, TWO_PI)
        a[a >= TWO_PI] = 0.0
        return a
