"""Files that readers other than h5py's HDF5 2.0 open: Debian's h5dump and h5ls (hdf5-tools, HDF5
1.10) over a `rig sim` log, a finished `rig acquire` log, a SIGKILLed log after `rig recover`,
an estimates file and a format-1 log after `rig recover --compat`. Each opens with exit 0 and
no error line, and its values for a few rows equal h5py's. The tools are installed with apt-get
where missing (as CI can); the tests skip only where apt-get cannot be used."""
from __future__ import annotations

import fcntl
import os
import re
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from acquire_support import rig_mock
from log_support import GUARD_S, assert_plain_attributes, killed_log, rig, write_format1_log
from mock_support import scene_table, write_scene

pytestmark = pytest.mark.timeout(600)
TOOLS = ("h5dump", "h5ls")
APT_TIMEOUT_S = 540
APT_ENV = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}


def _apt(prefix: list[str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, "apt-get", "-qq", "-o", "DPkg::Lock::Timeout=300", *args], env=APT_ENV,
                          capture_output=True, text=True, timeout=APT_TIMEOUT_S)


def _install_hdf5_tools() -> None:
    """apt-get install hdf5-tools (once across test workers: a file lock), updating the package
    lists first only if the install fails without; skip only where apt-get cannot be used."""
    if shutil.which("apt-get") is None:
        pytest.skip("h5dump is not installed and this system has no apt-get to install hdf5-tools with")
    prefix: list[str] = []
    if os.geteuid() != 0:
        sudo = shutil.which("sudo")
        if sudo is None or subprocess.run([sudo, "-n", "true"], capture_output=True).returncode != 0:
            pytest.skip("h5dump is not installed and installing hdf5-tools needs root (no passwordless sudo)")
        prefix = [sudo, "-n"]
    with open(Path(os.environ.get("TMPDIR", "/tmp")) / "rig-bench-hdf5-tools.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another worker may be installing them this moment
        if all(shutil.which(t) for t in TOOLS):
            return
        r = _apt(prefix, "install", "-y", "--no-install-recommends", "hdf5-tools")
        if r.returncode != 0:
            update = _apt(prefix, "update")
            r = _apt(prefix, "install", "-y", "--no-install-recommends", "hdf5-tools")
            if r.returncode != 0:
                pytest.fail(f"apt-get install hdf5-tools failed: {(update.stderr + r.stderr).strip()[-800:]}")


@pytest.fixture(scope="session")
def h5tools() -> dict[str, str]:
    """Paths of h5dump and h5ls, from a distribution's HDF5 older than 2.0."""
    if not all(shutil.which(t) for t in TOOLS):
        _install_hdf5_tools()
    tools = {t: shutil.which(t) for t in TOOLS}
    assert all(tools.values()), tools
    version = subprocess.run([tools["h5dump"], "--version"], capture_output=True, text=True).stdout
    m = re.search(r"Version (\d+)\.(\d+)\.(\d+)", version)
    assert m, version
    if (int(m[1]), int(m[2])) >= (2, 0):
        pytest.skip(f"h5dump here is HDF5 {m[0]}: not one of the older readers these tests are about")
    return tools


def h5dump_values(h5dump: str, path: Path, dataset: str, start: int, count: int, tmp_path: Path) -> list:
    """Rows [start, start + count) of a dataset as h5dump prints them (17 significant digits)."""
    with h5py.File(path, "r") as f:
        ndim = f[dataset].ndim
        width = f[dataset].shape[1] if ndim == 2 else 1
        is_text = f[dataset].dtype.kind == "S"
    out = tmp_path / "values.txt"
    sel = ["-s", f"{start},0" if ndim == 2 else str(start), "-c", f"{count},{width}" if ndim == 2 else str(count)]
    fmt = [] if is_text else ["-m", "%.17g"]
    r = subprocess.run([h5dump, "-d", dataset, *sel, *fmt, "-y", "-w", "0", "-o", str(out), str(path)],
                       capture_output=True, text=True, timeout=GUARD_S)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    text = out.read_text()
    if is_text:
        # fixed-length strings are padded with NULs, which h5dump shows as \000 (numpy strips them)
        return [re.sub(r"(\\000)+$", "", s).encode() for s in re.findall(r'"((?:[^"\\]|\\.)*)"', text)]
    return [float(v) for v in re.split(r"[,\s]+", text.strip()) if v]


def assert_readable_elsewhere(tools: dict[str, str], path: Path, rows: dict[str, tuple[int, int]],
                              tmp_path: Path) -> None:
    """h5dump (the whole file) and h5ls -r exit 0 without an error line; h5dump's values of the
    given rows (dataset: (start, count)) equal h5py's."""
    dump = subprocess.run([tools["h5dump"], str(path)], capture_output=True, text=True, timeout=GUARD_S)
    assert dump.returncode == 0 and dump.stderr == "", dump.stderr[-2000:]
    assert "h5dump error" not in dump.stdout
    listing = subprocess.run([tools["h5ls"], "-r", str(path)], capture_output=True, text=True, timeout=GUARD_S)
    assert listing.returncode == 0 and listing.stderr == "" and "ERROR" not in listing.stdout, listing.stdout
    with h5py.File(path, "r") as f:
        for dataset, (start, count) in rows.items():
            mine = f[dataset][start:start + count]
            assert len(mine) == count, dataset
            theirs = h5dump_values(tools["h5dump"], path, dataset, start, count, tmp_path)
            if mine.dtype.kind == "S":
                assert theirs == list(mine), dataset
            else:
                np.testing.assert_array_equal(np.array(theirs), mine.astype(float).ravel(), err_msg=dataset)


def refused_elsewhere(tools: dict[str, str], path: Path) -> bool:
    return subprocess.run([tools["h5dump"], "-H", str(path)], capture_output=True, timeout=GUARD_S).returncode != 0


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return write_scene(tmp_path_factory.mktemp("readers") / "s.toml", scene_table(odr_hz=1000.0, duration_s=1.0))


@pytest.mark.parametrize("compress", [False, True])
def test_a_sim_log(h5tools, scene, tmp_path, compress):
    path = tmp_path / "sim.h5"
    r = rig("sim", str(scene), "-o", str(path), "--quiet", *(["--compress"] if compress else []))
    assert r.returncode == 0, r.stderr
    assert_readable_elsewhere(h5tools, path, {"/samples/accel": (100, 5), "/samples/t": (0, 4),
                                              "/samples/seq": (995, 5), "/truth/omega": (500, 3),
                                              "/reference/fixed_accel": (7, 2)}, tmp_path)


def test_a_finished_acquire_log(h5tools, scene, tmp_path):
    path = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty") as mock:
        r = rig("acquire", "--port", mock.url, "--speed", "100", "--duration", "1", "-o", str(path),
                "--method", "quarter-turn", "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(path, "r") as f:
        n_est, n_events = len(f["estimates/quarter-turn/t"]), len(f["events/kind"])
    assert n_est > 10 and n_events > 3
    assert_readable_elsewhere(h5tools, path, {"/samples/accel": (200, 4), "/samples/t": (1000, 3),
                                              "/batches/host_time": (0, 2), "/events/kind": (0, n_events),
                                              "/estimates/quarter-turn/accel": (n_est - 3, 3)}, tmp_path)


def test_a_killed_log_after_recovery(h5tools, tmp_path):
    path = killed_log(tmp_path / "killed.h5", rows=2400)
    assert refused_elsewhere(h5tools, path)  # what `rig recover` is for
    r = rig("recover", str(path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert_readable_elsewhere(h5tools, path, {"/samples/accel": (2390, 10), "/truth/accel": (0, 3),
                                              "/events/kind": (0, 6)}, tmp_path)


def test_an_estimates_file(h5tools, scene, tmp_path):
    log, est = tmp_path / "sim.h5", tmp_path / "sim.est.h5"
    assert rig("sim", str(scene), "-o", str(log), "--quiet").returncode == 0
    r = rig("reprocess", str(log), "--method", "quarter-turn", "--method", "strapdown", "-o", str(est), "--quiet")
    assert r.returncode == 0, r.stderr
    assert_readable_elsewhere(h5tools, est, {"/estimates/quarter-turn/accel": (5, 3),
                                             "/estimates/quarter-turn/t": (0, 5),
                                             "/estimates/strapdown/omega": (0, 2)}, tmp_path)


def test_a_format_1_log_after_recover_compat(h5tools, tmp_path):
    path = tmp_path / "old.h5"
    write_format1_log(path)
    assert refused_elsewhere(h5tools, path)
    r = rig("recover", "--compat", str(path), "--quiet")
    assert r.returncode == 0, r.stderr
    assert_readable_elsewhere(h5tools, path, {"/samples/accel": (1000, 4), "/events/kind": (0, 1)}, tmp_path)


def test_attributes_are_fixed_length_strings_and_plain_numbers(scene, tmp_path):
    """No numpy-specific types (h5py's bool enum) and no variable-length strings, in any file written."""
    log, est = tmp_path / "sim.h5", tmp_path / "sim.est.h5"
    assert rig("sim", str(scene), "-o", str(log), "--quiet").returncode == 0
    assert rig("reprocess", str(log), "-o", str(est), "--quiet").returncode == 0
    recovered = killed_log(tmp_path / "killed.h5", rows=400)
    assert rig("recover", str(recovered), "--quiet").returncode == 0
    for path in (log, est, recovered):
        assert_plain_attributes(path)
