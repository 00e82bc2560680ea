"""The estimator configurations a benchmark compares: every registered method with its parameter
sets (window length, output rate, filter tuning; a method without a grid here: its defaults)."""
from __future__ import annotations

from dataclasses import dataclass

from estimator import Estimator, Inputs, MethodSpec, make_estimator, make_params, method_spec, method_specs
from rigcore.riginfo import RigInfo


@dataclass(frozen=True)
class Config:
    """One method with one parameter set."""

    method: str
    params: tuple[tuple[str, object], ...] = ()

    @property
    def param_dict(self) -> dict:
        return dict(self.params)

    @property
    def label(self) -> str:
        """Short name for charts: the method and the parameters the benchmark varies."""
        parts = []
        params = self.param_dict
        for key in _LABELS:
            if key in params:
                value = params[key]
                text = {True: "on", False: "off"}.get(value) if isinstance(value, bool) else f"{value:g}"
                parts.append(f"{_LABELS[key]}={text}")
        return " ".join([self.method] + parts)

    @property
    def spec(self) -> MethodSpec:
        return method_spec(self.method)

    @property
    def uses_fixed(self) -> bool:
        """The method reads the fixed twins instead of the disc sensors."""
        return self.spec.inputs is Inputs.FIXED

    def typed_params(self):
        """The method's parameter dataclass: these parameters, defaults for the rest."""
        return make_params(self.method, **self.param_dict)

    def make(self, rig: RigInfo) -> Estimator:
        return make_estimator(self.method, rig, **self.param_dict)


def config(method: str, **params) -> Config:
    return Config(method, tuple(sorted(params.items())))


def bench_methods() -> list[MethodSpec]:
    """Every registered method, those on the discs first, then the fixed-sensor baselines (the
    order of the tables and legends)."""
    return sorted(method_specs(), key=lambda s: s.inputs is Inputs.FIXED)


def with_defaults(configs: list[Config]) -> list[Config]:
    """`configs`, then the defaults of every registered method they leave out."""
    named = {c.method for c in configs}
    return configs + [config(s.name) for s in bench_methods() if s.name not in named]


_LABELS = {"window_turns": "K", "rate_hz": "out", "lag_s": "lag", "jerk_density": "jerk",
           "harmonics_2w": "2w", "trend": "trend"}


def bench_configs(quick: bool = False) -> list[Config]:
    """The benchmark grid; `quick` keeps the extremes and the defaults of each axis."""
    windows = (1, 4, 16) if quick else (1, 2, 4, 8, 16)
    demod_rates = (100.0,) if quick else (50.0, 100.0, 400.0)
    lags = (0.0, 0.05, 0.2) if quick else (0.0, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2)
    out = [config("quarter-turn")]
    out += [config("demod", window_turns=k, rate_hz=r) for k in windows for r in demod_rates]
    out += [config("demod", window_turns=4, rate_hz=100.0, harmonics_2w=True)]
    out += [config("demod", window_turns=4, rate_hz=100.0, trend=False)] if not quick else []
    out += [config("kalman", lag_s=lag) for lag in lags]
    out += [config("smoother")] + ([config("smoother", jerk_density=300.0)] if not quick else [])
    out += [config("strapdown"), config("strapdown", rate_hz=100.0)]
    if not quick:
        out += [config("strapdown", rate_hz=400.0)]
    return with_defaults(out)
