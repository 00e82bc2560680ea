"""`rig export` round trips: each format read back by its own reader (mcap, pyarrow, xarray, the
csv module) gives the log's rows, times and values; `daq.load_log` has the same names and units;
exporting never modifies the log; bad output names are one line and exit 2."""
from __future__ import annotations

import csv
import hashlib
import json
import math

import numpy as np
import pytest

import daq
from acquire_support import rig_mock
from daq.cli import main
from daq.layout import LogReader, read_estimates
from mock_support import scene_table, write_scene


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """An acquired log (live estimates, events, batches), a simulated one (truth, reference) and a
    reprocessing output of two methods."""
    d = tmp_path_factory.mktemp("export")
    scene = write_scene(d / "scene.toml", scene_table(odr_hz=1000.0, duration_s=3.0))
    acquired = d / "acq.h5"
    with rig_mock(scene, d, "pty") as mock:
        assert main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "1.5", "--method", "demod",
                     "-o", str(acquired), "--quiet"]) == 0
        mock.stop()
    sim = d / "sim.h5"
    assert main(["sim", str(scene), "-o", str(sim), "--quiet"]) == 0
    est = d / "est.h5"
    assert main(["reprocess", str(sim), "--method", "demod", "--method", "kalman", "-o", str(est), "--quiet"]) == 0
    return {"acquired": acquired, "sim": sim, "est": est}


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def expected_samples(path) -> dict[str, np.ndarray]:
    """The log's sample rows under the exported names, read here from the HDF5 file itself."""
    with LogReader(path) as log:
        n = log.n_samples
        out = {"time": log.column("samples/t", 0, n), "seq": log.column("samples/seq", 0, n),
               "segment": log.column("samples/segment", 0, n)}
        groups = [("accel", "samples/accel", "m_s2"), ("angle", "samples/angle", "rad"),
                  ("disc_rate", "samples/disc_rate", "rad_s")]
        if log.has_truth:
            groups += [("truth_accel", "truth/accel", "m_s2"), ("truth_omega", "truth/omega", "rad_s"),
                       ("fixed_accel", "reference/fixed_accel", "m_s2")]
        for prefix, ds, unit in groups:
            values = log.column(ds, 0, n)
            for i, a in enumerate("xyz"):
                out[f"{prefix}_{a}_{unit}"] = values[:, i]
    return out


def expected_estimates(est: dict[str, np.ndarray], method: str) -> dict[str, np.ndarray]:
    out = {f"{method}_time": est["t"], f"{method}_valid": est["valid"], f"{method}_reason": est["reason"]}
    for i, a in enumerate("xyz"):
        out[f"{method}_accel_{a}_m_s2"] = est["accel"][:, i]
        out[f"{method}_omega_{a}_rad_s"] = est["omega"][:, i]
    return out


def assert_same(got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for name, w in want.items():
        g = np.asarray(got[name])
        assert len(g) == len(w), name
        np.testing.assert_array_equal(g.astype(np.asarray(w).dtype), w, err_msg=name)


def test_parquet_and_csv_round_trip_the_samples(logs, tmp_path, capsys):
    import pyarrow.parquet as pq

    log = logs["acquired"]
    before = _digest(log)
    want = expected_samples(log)
    assert len(want["time"]) > 1000 and np.ptp(want["accel_z_m_s2"]) > 0
    pq_path, csv_path = tmp_path / "run.parquet", tmp_path / "run.csv"
    assert main(["export", str(log), "-o", str(pq_path), "--quiet"]) == 0
    assert main(["export", str(log), "-o", str(csv_path), "--quiet"]) == 0
    assert f"samples ({len(want['time'])} rows)" in capsys.readouterr().out
    table = pq.read_table(pq_path)
    assert_same(table.to_pydict(), want)
    field = table.schema.field("accel_x_m_s2")
    assert field.metadata[b"units"] == b"m s-2" and b"disc about X" in field.metadata[b"long_name"]
    assert json.loads(table.schema.metadata[b"rig"])["serial_number"]
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    got = {name: [float(r[i]) for r in body] for i, name in enumerate(header)}
    assert_same(got, want)
    assert _digest(log) == before


def test_netcdf_and_load_log_give_one_dataset_with_cf_attributes(logs, tmp_path):
    import xarray as xr

    log = logs["acquired"]
    before = _digest(log)
    nc = tmp_path / "run.nc"
    assert main(["export", str(log), "-o", str(nc), "--quiet"]) == 0
    want = expected_samples(log)
    with LogReader(log) as r:
        est = expected_estimates(r.estimates("demod"), "demod")
        events = r.events()
    for ds in (xr.open_dataset(nc, engine="h5netcdf"), daq.load_log(log)):
        with ds:
            assert ds.sizes["time"] == len(want["time"]) and ds.sizes["demod_time"] == len(est["demod_time"])
            assert_same({k: ds[k].values for k in want}, want)
            assert_same({k: ds[k].values for k in est}, est)
            assert ds["accel_y_m_s2"].attrs["units"] == "m s-2" and ds["time"].attrs["units"] == "s"
            assert ds["disc_rate_z_rad_s"].attrs["long_name"].endswith("disc about Z")
            assert "not_at_speed" in ds["demod_reason"].attrs["flag_meanings"].split()
            assert list(ds["event_kind"].values) == [e["kind"] for e in events] and len(events) >= 3
            np.testing.assert_array_equal(ds["event_host_time"].values, [e["host_time_s"] for e in events])
            assert json.loads(ds.attrs["rig"])["odr_hz"] == 1000.0
    assert _digest(log) == before


def test_mcap_has_every_table_as_a_channel_with_device_log_times(logs, tmp_path):
    from mcap.reader import make_reader

    log = logs["acquired"]
    before = _digest(log)
    out = tmp_path / "run.mcap"
    assert main(["export", str(log), "-o", str(out), "--quiet"]) == 0
    with LogReader(log) as r:
        est = expected_estimates(r.estimates("demod"), "demod")
        events = r.events()
    want = expected_samples(log)
    by_topic: dict[str, list] = {}
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        for channel in summary.channels.values():
            assert channel.message_encoding == "json" and schemas[channel.schema_id].encoding == "jsonschema"
        for _, channel, message in reader.iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    assert set(by_topic) == {"/samples", "/estimates/demod", "/events"}
    for topic, expected, time_col in (("/samples", want, "time"), ("/estimates/demod", est, "demod_time")):
        msgs = by_topic[topic]
        got = {k: [np.nan if m[k] is None else m[k] for _, m in msgs] for k in msgs[0][1]}
        assert_same(got, expected)
        t = expected[time_col]
        np.testing.assert_array_equal([lt for lt, _ in msgs], np.rint(np.maximum(t, 0) * 1e9).astype(np.uint64))
    ev = by_topic["/events"]
    assert [m["event_kind"] for _, m in ev] == [e["kind"] for e in events]
    last_row_ns = int(round(want["time"][-1] * 1e9))
    for (log_time, m), e in zip(ev, events):
        if math.isfinite(e["t_s"]):
            assert log_time == int(round(e["t_s"] * 1e9)) and m["event_time"] == e["t_s"]
        else:  # no device time of its own: placed on the device clock by its host time
            assert m["event_time"] is None and 0 <= log_time <= last_row_ns
    assert [lt for lt, _ in ev] == sorted(lt for lt, _ in ev)  # in the order they happened
    assert _digest(log) == before


def test_simulated_logs_and_estimates_files_export_too(logs, tmp_path):
    import pyarrow.parquet as pq
    import xarray as xr

    sim, est = logs["sim"], logs["est"]
    assert main(["export", str(sim), "-o", str(tmp_path / "sim.parquet"), "--quiet"]) == 0
    assert_same(pq.read_table(tmp_path / "sim.parquet").to_pydict(), expected_samples(sim))
    assert main(["export", str(est), "-o", str(tmp_path / "k.parquet"), "--table", "kalman", "--quiet"]) == 0
    assert_same(pq.read_table(tmp_path / "k.parquet").to_pydict(),
                expected_estimates(read_estimates(est, "kalman"), "kalman"))
    assert main(["export", str(est), "-o", str(tmp_path / "est.nc"), "--quiet"]) == 0
    with xr.open_dataset(tmp_path / "est.nc", engine="h5netcdf") as ds:
        for m in ("demod", "kalman"):
            assert_same({k: ds[k].values for k in expected_estimates(read_estimates(est, m), m)},
                        expected_estimates(read_estimates(est, m), m))


@pytest.mark.parametrize("args, words", [
    (["-o", "{d}/out.xyz"], ["unknown format", ".xyz"]),
    (["-o", "{d}/out"], ["unknown format"]),
    (["-o", "{d}/exists.csv"], ["file exists", "--overwrite"]),
    (["-o", "{d}/no/such/folder.csv"], ["does not exist"]),
    (["-o", "{d}/x.mcap", "--table", "samples"], ["--table"]),
    (["-o", "{d}/x.csv", "--table", "nope"], ["no table 'nope'", "samples"]),
])
def test_bad_outputs_are_one_line_and_exit_2(logs, tmp_path, capsys, args, words):
    (tmp_path / "exists.csv").write_text("keep")
    assert main(["export", str(logs["acquired"]), *[a.format(d=tmp_path) for a in args]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert (tmp_path / "exists.csv").read_text() == "keep"
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no partial file left


def test_estimates_file_of_several_methods_needs_a_table_for_one_table_formats(logs, tmp_path, capsys):
    assert main(["export", str(logs["est"]), "-o", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err
    assert "--table" in err and "demod, kalman" in err
    assert main(["export", str(logs["est"]), "-o", str(logs["est"]), "--overwrite"]) == 2
    assert "unknown format" in capsys.readouterr().err
