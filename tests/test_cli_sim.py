"""`rig sim` and `rig reprocess` as a user runs them: outputs, determinism, bad input."""
from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from daq.cli import main
from daq.layout import LogReader

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def rig(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "daq.cli", *args], capture_output=True, text=True)


def dataset_digest(path: Path) -> str:
    """Hash of every dataset's bytes and every attribute except creation/close times."""
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            h.update(name.encode())
            if isinstance(obj, h5py.Dataset):
                h.update(np.ascontiguousarray(obj[()]).tobytes())
        f.visititems(visit)
        for k in sorted(f.attrs):
            if not k.endswith("unix_s"):
                h.update(k.encode() + str(f.attrs[k]).encode())
    return h.hexdigest()


def test_same_scene_and_seed_give_the_same_file_contents(tmp_path):
    a, b, c = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "c.h5"
    scene = str(SCENES / "paper-table1.toml")
    assert main(["sim", scene, "-o", str(a), "--duration", "3", "--quiet"]) == 0
    assert main(["sim", scene, "-o", str(b), "--duration", "3", "--quiet"]) == 0
    assert main(["sim", scene, "-o", str(c), "--duration", "3", "--seed", "7", "--quiet"]) == 0
    assert dataset_digest(a) == dataset_digest(b)
    assert dataset_digest(a) != dataset_digest(c)
    with LogReader(a) as log:
        assert log.attr("scene")["duration_s"] == 3.0
        t, accel, omega = log.truth()
        assert len(t) == log.n_samples > 150  # quarter-turn at 100 rad/s: 63.7 samples/s
        assert np.all(np.diff(t) > 0)


BAD_SCENES = {
    "unknown-key": ("[rig]\nradius_m = 0.005\ncolour = 'red'\n", "colour"),
    "wrong-type": ("[sensor.y]\nbias_m_s2 = 'abc'\n", "bias_m_s2"),
    "missing-replay": ("[motion]\nkind = 'replay'\nfile = 'nowhere.csv'\n", "file"),
    "negative-radius": ("[rig]\nradius_m = -0.005\n", "radius_m"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_is_one_line_exit_2_and_no_output(tmp_path, case):
    body, key = BAD_SCENES[case]
    scene = tmp_path / f"{case}.toml"
    scene.write_text("duration_s = 1.0\n" + body)
    out = tmp_path / "run.h5"
    r = rig("sim", str(scene), "-o", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert scene.name in lines[0] and key in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [scene]


def test_unknown_option_is_exit_2(tmp_path):
    r = rig("sim", str(SCENES / "paper-table1.toml"), "-o", str(tmp_path / "x.h5"), "--bogus")
    assert r.returncode == 2 and "--bogus" in r.stderr and "Traceback" not in r.stderr


def test_reprocess_writes_a_new_file_and_leaves_the_input_alone(tmp_path):
    run, est = tmp_path / "run.h5", tmp_path / "est.h5"
    assert main(["sim", str(SCENES / "paper-table1.toml"), "-o", str(run), "--duration", "4", "--quiet"]) == 0
    before = dataset_digest(run)
    mtime = run.stat().st_mtime_ns
    assert main(["reprocess", str(run), "--method", "quarter-turn", "--method", "strapdown",
                 "-o", str(est), "--quiet"]) == 0
    assert dataset_digest(run) == before and run.stat().st_mtime_ns == mtime
    with h5py.File(est, "r") as f:
        qt, sd = f["estimates/quarter-turn"], f["estimates/strapdown"]
        assert qt["accel"].shape[1] == 3 and qt["omega"].shape == qt["accel"].shape
        assert len(qt["t"]) >= 60  # one estimate per turn: 15.9 turns/s
        assert np.isnan(sd["omega"][()]).all()
    # an existing output needs --overwrite; the output is never the input
    r = rig("reprocess", str(run), "-o", str(est))
    assert r.returncode == 2 and "exists" in r.stderr
    r = rig("reprocess", str(run), "-o", str(run), "--overwrite")
    assert r.returncode == 2 and "input" in r.stderr


def test_reprocess_several_inputs_in_parallel_equals_one_at_a_time(tmp_path):
    """-j 2: two worker processes of a Dask LocalCluster, the code path of a cluster."""
    runs = []
    for seed in (1, 2):
        p = tmp_path / f"run{seed}.h5"
        assert main(["sim", str(SCENES / "paper-table1.toml"), "-o", str(p), "--duration", "2",
                     "--seed", str(seed), "--quiet"]) == 0
        runs.append(str(p))
    outdir, serial = tmp_path / "est", tmp_path / "serial"
    outdir.mkdir()
    serial.mkdir()
    fast = ["--method", "quarter-turn"]
    assert main(["reprocess", *runs, *fast, "-j", "2", "-o", str(outdir), "--quiet"]) == 0
    outs = sorted(p.name for p in outdir.iterdir())
    assert outs == ["run1.est.h5", "run2.est.h5"]
    with h5py.File(outdir / "run1.est.h5") as a, h5py.File(outdir / "run2.est.h5") as b:
        assert not np.array_equal(a["estimates/quarter-turn/accel"][()], b["estimates/quarter-turn/accel"][()])
    assert main(["reprocess", *runs, *fast, "-o", str(serial), "--quiet"]) == 0
    for name in outs:
        assert dataset_digest(outdir / name) == dataset_digest(serial / name)


def test_reprocess_of_a_corrupt_file_is_exit_2(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5 at all" * 100)
    r = rig("reprocess", str(bad), "-o", str(tmp_path / "e.h5"))
    assert r.returncode == 2 and "bad.h5" in r.stderr and "Traceback" not in r.stderr


def test_reprocess_gives_each_method_only_its_own_parameters(tmp_path):
    run = tmp_path / "run.h5"
    assert main(["sim", str(SCENES / "paper-table1.toml"), "-o", str(run), "--duration", "3", "--quiet"]) == 0
    est = tmp_path / "est.h5"
    assert main(["reprocess", str(run), "--method", "quarter-turn", "--method", "demod",
                 "--window-turns", "2", "--rate", "50", "-o", str(est), "--quiet"]) == 0
    with h5py.File(est) as f:
        t = f["estimates/demod/t"][()]
        assert abs(len(t) - 50 * 3) <= 2  # --rate reached demod
        assert np.all(np.diff(t) > 0)  # labels stay in time order, valid or not
    r = rig("reprocess", str(run), "--method", "quarter-turn", "--window-turns", "2", "-o", str(tmp_path / "x.h5"))
    assert r.returncode == 2 and "--window-turns" in r.stderr and not (tmp_path / "x.h5").exists()
