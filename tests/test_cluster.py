"""`rig reprocess`, `rig bench` and the stability sweeps on a real Dask cluster (a `dask scheduler`
and two `dask worker` processes on 127.0.0.1, started here): the results equal a run in this
process bit for bit, a corrupt log among several fails alone and is named, the others' outputs
are kept; a log cut into spans (where its methods allow it) gives the output of a whole run."""
from __future__ import annotations

import functools
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

import bench.benchmark as benchmark
from bench.conditions import conditions
from bench.configs import config
from bench.stability import run_sweeps, to_json
from bench_support import shorten_motion
from cluster import Where
from cluster_support import LocalDaskCluster
from daq.cli import main
from daq.reprocess_tasks import spans_of
from estimator import make_params, method_spec
from log_support import assert_same_contents, contents, rig

pytestmark = [pytest.mark.timeout(1200), pytest.mark.xdist_group("dask-cluster")]

SCENES = Path(__file__).resolve().parents[1] / "scenes"
TIMING_FIELDS = ("samples_per_s", "speed_vs_yardstick", "machine")
"""What a benchmark record measures in time where it ran: everything else is the same anywhere."""
RIPPLE = next(c for c in conditions(quick=True) if c.name == "ripple")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = LocalDaskCluster(tmp_path_factory.mktemp("dask"), n_workers=2)
    yield c
    c.stop()


def _sim(path: Path, scene: str, seed: int, duration_s: float = 2.0) -> Path:
    assert main(["sim", str(SCENES / f"{scene}.toml"), "-o", str(path), "--duration", str(duration_s),
                 "--seed", str(seed), "--quiet"]) == 0
    return path


def _attrs(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        return {k: f.attrs[k] for k in f.attrs if k != "created_unix_s"}


def assert_same_output(a: Path, b: Path) -> None:
    """Every dataset and every attribute (but the creation time) equal, bit for bit."""
    assert_same_contents(contents(a), contents(b))
    assert _attrs(a) == _attrs(b)


def test_reprocess_on_the_cluster_equals_the_local_run_and_a_corrupt_log_fails_alone(cluster, tmp_path):
    logs = [_sim(tmp_path / f"run{seed}.h5", "paper-table1", seed) for seed in (1, 2, 3)]
    bad = tmp_path / "cut.h5"  # a copy that stopped halfway
    bad.write_bytes(logs[0].read_bytes()[: logs[0].stat().st_size // 2])
    inputs = [str(logs[0]), str(bad), str(logs[1]), str(logs[2])]
    methods = ["--method", "quarter-turn", "--method", "demod", "--method", "strapdown"]
    on_cluster, here = tmp_path / "cluster", tmp_path / "here"
    on_cluster.mkdir()
    here.mkdir()

    r = rig("reprocess", *inputs, *methods, "--scheduler", cluster.address, "-o", str(on_cluster), "--quiet",
            timeout_s=600)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    errors = r.stderr.strip().splitlines()
    assert len(errors) == 2, r.stderr
    assert errors[0].startswith("rig reprocess: error: ") and str(bad) in errors[0] and "HDF5" in errors[0]
    assert errors[1] == (f"rig reprocess: error: 1 of 4 logs failed ({bad}: errors above); "
                         "the outputs of the others are written")
    written = r.stdout.strip().splitlines()
    assert [line.split(":")[0] for line in written] == [str(on_cluster / f"run{s}.est.h5") for s in (1, 2, 3)]
    assert sorted(p.name for p in on_cluster.iterdir()) == ["run1.est.h5", "run2.est.h5", "run3.est.h5"]

    assert main(["reprocess", *map(str, logs), *methods, "-o", str(here), "--quiet"]) == 0
    for seed in (1, 2, 3):
        assert_same_output(on_cluster / f"run{seed}.est.h5", here / f"run{seed}.est.h5")
    with h5py.File(here / "run1.est.h5") as f:
        assert len(f["estimates/quarter-turn/t"]) > 20 and len(f["estimates/demod/t"]) > 100


def test_a_long_log_in_spans_on_the_cluster_equals_one_whole_run(cluster, tmp_path):
    logs = [_sim(tmp_path / f"w{seed}.h5", "white-noise-4k", seed, 3.0) for seed in (1, 2)]
    spanned, whole = tmp_path / "spanned", tmp_path / "whole"
    spanned.mkdir()
    whole.mkdir()
    rules = [functools.partial(method_spec("strapdown").restarts, make_params("strapdown", rate_hz=90.0))]
    spans = spans_of(logs[0], rules, 0.7)
    assert len(spans) == 5 and spans[0][0] == 0 and all(a[1] == b[0] for a, b in zip(spans, spans[1:]))

    r = rig("reprocess", *map(str, logs), "--method", "strapdown", "--rate", "90", "--span-s", "0.7",
            "--scheduler", str(cluster.scheduler_file), "-o", str(spanned), "--quiet", timeout_s=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("(in 5 spans)") == 2, r.stdout
    assert sorted(p.name for p in spanned.iterdir()) == ["w1.est.h5", "w2.est.h5"]  # the spans' files are gone
    assert main(["reprocess", *map(str, logs), "--method", "strapdown", "--rate", "90", "-o", str(whole),
                 "--quiet"]) == 0
    for seed in (1, 2):
        assert_same_output(spanned / f"w{seed}.est.h5", whole / f"w{seed}.est.h5")


@pytest.fixture()
def small_plan(monkeypatch):
    cfgs = [config("demod", window_turns=1), config("quarter-turn")]
    scenes = (("white-noise-4k", 2.0), ("paper-table1", 4.0))
    monkeypatch.setattr(benchmark, "plan", lambda quick: benchmark.BenchPlan(quick, 1, cfgs, scenes, 1.0))
    shorten_motion(monkeypatch)


def test_bench_and_stability_sweeps_on_the_cluster_equal_a_local_run(cluster, small_plan, tmp_path):
    results = {}
    for where, args in (("cluster", ["--scheduler", cluster.address]), ("here", [])):
        out = tmp_path / where
        assert main(["bench", "--quick", "--quiet", "-o", str(out), *args]) == 0
        results[where] = json.loads((out / "results.json").read_text())
        for chart in ("bench-accuracy-latency.png",):
            results[where, chart] = (out / chart).read_bytes()
    assert len(results["here"]["standard"]) == 2 * 2
    for a, b in zip(results["cluster"]["standard"], results["here"]["standard"], strict=True):
        assert {k: v for k, v in a.items() if k not in TIMING_FIELDS} == \
            {k: v for k, v in b.items() if k not in TIMING_FIELDS}
        assert a["samples_per_s"] > 0 and a["machine"]["yardstick_rows_per_s"] > 0
    motion = {where: results[where]["real_motion"] for where in ("cluster", "here")}
    assert len(motion["here"]["records"]) == 2 * (2 - len(motion["here"]["skipped"]))  # the record, one flight
    for a, b in zip(motion["cluster"]["records"], motion["here"]["records"], strict=True):
        assert {k: v for k, v in a.items() if k not in TIMING_FIELDS} == \
            {k: v for k, v in b.items() if k not in TIMING_FIELDS}
    assert {k: v for k, v in motion["cluster"].items() if k != "records"} == \
        {k: v for k, v in motion["here"].items() if k != "records"}
    assert results["cluster", "bench-accuracy-latency.png"] == results["here", "bench-accuracy-latency.png"]

    sweep = {"quick": True, "only": ["ripple"], "methods": ["quarter-turn", "demod", "strapdown"],
             "duration_s": 2.0, "progress": False}
    points, delays = run_sweeps(**sweep, where=Where(scheduler=cluster.address))
    local_points, local_delays = run_sweeps(**sweep)
    assert json.dumps(to_json(points)) == json.dumps(to_json(local_points)) and len(points) == 3 * len(RIPPLE.points)
    np.testing.assert_equal(delays, local_delays)
    assert all(delays[m] > 0 for m in sweep["methods"])
