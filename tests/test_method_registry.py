"""The method registry: what every method declares holds, and a method added by one registration
reaches `rig reprocess`, `rig acquire`'s checks, the benchmark's configurations, spans and
charts, with nothing else edited."""
from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import h5py
import matplotlib.pyplot as plt
import numpy as np
import pytest

import estimator.registry as registry
from daq.cli import main
from daq.layout import LogReader
from estimator import ChartStyle, Timing, make_estimator, make_params, method_names, method_specs, register
from rigcore.riginfo import RigInfo

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"
TIMING = Timing(turn_s=2 * math.pi / 100.0, sample_period_s=1 / 4000.0)


@pytest.mark.parametrize("spec", method_specs(), ids=lambda s: s.name)
def test_what_each_method_declares_holds(spec):
    params = make_params(spec.name)
    assert dataclasses.is_dataclass(params) and type(params) is spec.params
    assert isinstance(make_estimator(spec.name, RigInfo()), spec.estimator)
    assert spec.summary and "\n" not in spec.summary
    span = spec.span_s(params, TIMING)
    assert span is None or (math.isfinite(span) and span > 0)
    if spec.response is not None:  # unbiased at DC, and no method amplifies a sinusoid
        assert spec.response(params, 0.0, TIMING) == pytest.approx(1.0, abs=1e-12)
        gains = [abs(spec.response(params, f, TIMING)) for f in np.geomspace(1e-2, 1e3, 200)]
        assert max(gains) <= 1.0 + 1e-12


def test_every_method_has_a_chart_style_of_its_own():
    styles = [s.style for s in method_specs()]
    assert len(set(styles)) == len(styles) == len(method_names())


def test_a_name_or_a_style_already_taken_is_refused(isolated_registry):
    demod = registry.method_spec("demod")
    with pytest.raises(ValueError, match="already registered"):
        register(dataclasses.replace(demod, style=ChartStyle("v", "tab:purple")))
    with pytest.raises(ValueError, match="already taken"):
        register(dataclasses.replace(demod, name="demod-copy"))


@pytest.fixture
def isolated_registry(monkeypatch):
    """Registrations made in the test are gone after it."""
    monkeypatch.setattr(registry, "_METHODS", dict(registry._METHODS))


@pytest.fixture
def copies(isolated_registry):
    """Two methods added by one registration each: demod as an offline-only method, and
    strapdown under another name (fixed-sensor input)."""
    register(dataclasses.replace(registry.method_spec("demod"), name="demod-copy", causal=False,
                                 style=ChartStyle("v", "tab:purple")))
    register(dataclasses.replace(registry.method_spec("strapdown"), name="strapdown-copy",
                                 style=ChartStyle("P", "tab:brown")))


def test_reprocess_runs_a_registered_method_on_the_input_it_declares(copies, tmp_path):
    run, est = tmp_path / "run.h5", tmp_path / "est.h5"
    assert main(["sim", str(SCENES / "white-noise-4k.toml"), "-o", str(run), "--duration", "1.5", "--quiet"]) == 0
    assert main(["reprocess", str(run), "-o", str(est), "--quiet", "--method", "demod", "--method", "demod-copy",
                 "--method", "strapdown", "--method", "strapdown-copy"]) == 0
    with h5py.File(est, "r") as f:
        for name in ("demod", "strapdown"):
            ours, theirs = f[f"estimates/{name}-copy"], f[f"estimates/{name}"]
            assert len(ours["t"]) > 10
            for key in ("t", "accel", "valid", "reason"):
                np.testing.assert_array_equal(ours[key][()], theirs[key][()])
        fixed = f["estimates/strapdown-copy/accel"][()]
    with LogReader(run) as log:  # the fixed-sensor method read the reference (one estimate a row), not the discs
        reference = np.concatenate([b.accel_m_s2 for b in log.iter_batches(4096, accel_from="reference")])
    np.testing.assert_array_equal(fixed, reference)


@pytest.mark.parametrize("method, words", [("strapdown-copy", "needs fixed accelerometers"),
                                           ("demod-copy", "cannot run live")])
def test_acquire_refuses_a_method_that_cannot_run_on_a_rig(copies, method, words, tmp_path, capsys):
    assert main(["acquire", "--port", str(tmp_path / "no-such-port"), "--speed", "100", "--duration", "1",
                 "--method", method, "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"--method {method}" in err and words in err and "\n" not in err
    assert not (tmp_path / "x.h5").exists()


def test_the_bench_compares_and_draws_a_registered_method(copies):
    from bench import charts
    from bench.configs import bench_configs, config
    from bench.metrics import span_s
    from bench.physics import Demod, Theory
    from bench.real_flight import real_flight_configs
    from bench.scenes import build_scene, simulate

    assert config("demod-copy") in bench_configs(quick=True)
    assert config("strapdown-copy") in [c for c, _ in real_flight_configs()]
    run = simulate("short", build_scene("white-noise-4k", {"duration_s": 0.2}))
    assert span_s(config("demod-copy"), run, 0.05) == span_s(config("demod"), run, 0.05) > 0
    # the stability report's generic theory predicts from the declared response, as the derived one does
    generic, derived = Theory(config("demod-copy"), TIMING), Demod(config("demod"), TIMING)
    assert generic.accel_freq(0.01, 0.0).boundary == pytest.approx(derived.accel_freq(0.01, 0.0).boundary)
    assert generic.ripple(0.01, 0.0).boundary is None and "no first-order model" in generic.ripple(0.01, 0.0).why
    records = [{"method": s.name, "label": s.name, "samples_per_s": 1e6 * (i + 1), "latency_s": 0.01 * (i + 1),
                "rms_error_m_s2": 0.1 / (i + 1)} for i, s in enumerate(method_specs())]
    fig, ax = plt.subplots()
    charts._panel(ax, records, charts.THROUGHPUT)
    labels = ax.get_legend_handles_labels()[1]
    plt.close(fig)
    assert set(method_names()) <= set(labels)


def _holds_a_method(node: ast.expr) -> bool:
    """A variable or attribute that, by its name, holds a method name (`method`, `cfg.method`, `m`)."""
    name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else ""
    return name == "m" or name.endswith("method")


def _method_name_comparisons(path: Path) -> list[str]:
    """`x == "<a method name>"` (and !=, in) where x holds a method name, in one module."""
    names = set(method_names())
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.Compare):
            continue
        sides = [node.left, *node.comparators]
        about_method = any(_holds_a_method(s) for s in sides)
        literals = {c.value for s in sides for c in ast.walk(s) if isinstance(c, ast.Constant)}
        if about_method and literals & names:
            found.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_nothing_outside_a_method_branches_on_its_name():
    modules = [p for d in ("daq", "bench", "drivers", "mock_hw", "rigcore", "wire") for p in (REPO / d).rglob("*.py")]
    modules += [p for p in (REPO / "estimator").rglob("*.py")
                if p.stem not in {s.estimator.__module__.rpartition(".")[2] for s in method_specs()}]
    assert len(modules) > 50
    assert [hit for p in modules for hit in _method_name_comparisons(p)] == []
