"""Checksums: every chunked dataset of every file the project writes carries HDF5's fletcher32
filter; `rig inspect` reads every chunk and reports a damaged one (one line, exit 2), and
`rig reprocess` refuses a damaged log before any work (one line, exit 2, no output)."""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from daq.commands.sim import simulate_to_log
from daq.layout import FORMAT_VERSION, LogContents, LogReader, LogWriter
from log_support import checksummed, killed_log, one_error_line, rig
from mock_hw.model import load_scene
from mock_support import scene_table, write_scene
from rigcore.errors import LogFormatError
from rigcore.riginfo import RigInfo
from test_fuzz_log import estimates
from test_layout import make_batch

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return write_scene(tmp_path_factory.mktemp("cks") / "s.toml", scene_table(odr_hz=2000.0, duration_s=2.0))


def acquired_log(path: Path) -> Path:
    """What `rig acquire` writes (compressed, batches, events, live estimates)."""
    with LogWriter(path, source="acquire", attrs={"rig": RigInfo().to_dict()},
                   contents=LogContents(estimate_methods=("demod",)), chunk_rows=512) as w:
        for start in range(0, 4000, 400):
            w.append(make_batch(start, 400))
            w.add_event("gap", missing=1)
        w.append_estimates("demod", estimates(300))
    return path


def test_every_chunked_dataset_of_every_file_written_has_a_checksum(scene, tmp_path):
    sim, packed = tmp_path / "sim.h5", tmp_path / "packed.h5"
    simulate_to_log(load_scene(scene), sim, progress=False)
    simulate_to_log(load_scene(scene), packed, compress=True, progress=False)
    est = tmp_path / "sim.est.h5"
    assert rig("reprocess", str(sim), "-o", str(est), "--quiet").returncode == 0
    files = {"sim": sim, "sim --compress": packed, "acquire": acquired_log(tmp_path / "acq.h5"), "estimates": est,
             "killed": killed_log(tmp_path / "killed.h5", rows=800)}
    for name, path in files.items():
        found = checksummed(path)
        assert found and all(found.values()), (name, found)
        with h5py.File(path, "r", swmr=name == "killed") as f:
            assert f.attrs["format_version"] == FORMAT_VERSION == 2, name


def damage_chunk(path: Path, dataset: str, chunk: int) -> None:
    """Overwrite 4 bytes in the middle of one stored chunk (as a bad sector or a stray write would)."""
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(chunk)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        old = fh.read(4)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes(b ^ 0x5A for b in old))


@pytest.mark.parametrize("compress", [False, True])
@pytest.mark.parametrize("dataset", ["/samples/accel", "/truth/omega"])
def test_a_damaged_chunk_is_reported_by_inspect_and_refused_by_reprocess(scene, tmp_path, compress, dataset):
    path = tmp_path / "run.h5"
    simulate_to_log(load_scene(scene).with_overrides(duration_s=40.0), path, compress=compress, progress=False)
    with h5py.File(path, "r") as f:
        assert f[dataset].id.get_num_chunks() >= 2
    damage_chunk(path, dataset, 1)

    shown = rig("inspect", str(path))
    assert shown.returncode == 2 and shown.stdout == ""
    line = one_error_line(shown, "inspect", str(path), f"damaged data in {dataset}", "rows 65536-")
    assert "checksum" in line.lower()

    out = tmp_path / "run.est.h5"
    r = rig("reprocess", str(path), "-o", str(out), "--quiet")
    assert r.returncode == 2
    one_error_line(r, "reprocess", f"damaged data in {dataset}")
    assert not out.exists() and not list(tmp_path.glob(".run.est.h5*"))


def test_verify_reads_every_chunk_of_every_dataset(tmp_path):
    path = acquired_log(tmp_path / "acq.h5")
    stored = {}

    def count(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset):
            stored[name] = obj.id.get_num_chunks()
    with h5py.File(path, "r") as f:
        f.visititems(count)
    with LogReader(path) as log:
        v = log.verify()
    assert v.datasets == len(stored) and v.chunks == sum(stored.values()) and not v.unchecked and not v.skipped_rows
    damage_chunk(path, "/estimates/demod/accel", 0)
    with LogReader(path) as log:
        with pytest.raises(LogFormatError, match=r"damaged data in /estimates/demod/accel, rows 0-299"):
            log.verify()
        np.testing.assert_array_equal(log.column("samples/seq"), np.arange(4000))  # the rest still reads
