"""Data safety: nothing in the code base deserialises with pickle or runs text as code; logs carry
their metadata as JSON and readers validate it; the emulator listens on loopback unless told
otherwise; `rig acquire` never replaces an existing log unless asked, and then only once the
new log is complete (a killed replacement is named by `rig inspect` and adopted by `rig recover`)."""
from __future__ import annotations

import ast
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import psutil
import pytest

from acquire_support import AcquireProcess, rig_mock
from daq.commands.sim import simulate_to_log
from daq.layout import LogReader, LogWriter
from fault_support import GUARD_S, RATE_RAD_S, fault_scene, rig_command, rig_env
from log_support import assert_plain_attributes
from mock_hw.model import Simulator, load_scene
from mock_support import scene_table, write_scene
from rigcore.errors import LogFormatError
from rigcore.riginfo import RigInfo

pytestmark = pytest.mark.timeout(120)
REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("rigcore", "daq", "drivers", "estimator", "mock_hw", "tools")

BANNED_MODULES = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "jsonpickle", "shelve", "marshal", "joblib"}
BANNED_BUILTINS = {"eval", "exec", "compile", "__import__"}
BANNED_ATTRIBUTE_CALLS = {("yaml", "load"), ("yaml", "unsafe_load"), ("yaml", "full_load"), ("yaml", "load_all"),
                          ("pandas", "read_pickle"), ("pd", "read_pickle"), ("torch", "load")}


def unsafe_uses(source: str, name: str) -> list[str]:
    """Where `source` imports a pickling module, calls eval/exec/compile/__import__, calls an
    unsafe loader (yaml.load, read_pickle, ...) or passes allow_pickle=True."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        where = f"{name}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Import):
            found += [f"{where}: import {a.name}" for a in node.names if a.name.split(".")[0] in BANNED_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in BANNED_MODULES:
            found.append(f"{where}: from {node.module} import ...")
        elif isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in BANNED_BUILTINS:
                found.append(f"{where}: {f.id}()")
            elif (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name)
                  and (f.value.id, f.attr) in BANNED_ATTRIBUTE_CALLS):
                found.append(f"{where}: {f.value.id}.{f.attr}()")
            for kw in node.keywords:
                if kw.arg == "allow_pickle" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False):
                    found.append(f"{where}: allow_pickle=")
    return found


def python_sources() -> list[tuple[str, str]]:
    """(name, source) of every module of the packages, and of the Python in scripts/ (whole
    Python files, or the here-documents a shell script feeds to Python)."""
    out = [(str(p.relative_to(REPO)), p.read_text()) for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))]
    for p in sorted((REPO / "scripts").iterdir()):
        if not p.is_file():
            continue
        text = p.read_text(errors="replace")
        if text.startswith("#!") and "python" in text.splitlines()[0]:
            out.append((str(p.relative_to(REPO)), text))
        for i, body in enumerate(re.findall(r"<<\s*'?(\w+)'?\n(.*?)\n\1\n", text, flags=re.S)):
            out.append((f"{p.relative_to(REPO)} (here-document {i + 1})", body[1]))
    return out


def test_the_checker_finds_every_banned_use():
    snippets = ["import pickle", "from cloudpickle import loads", "import marshal as m", "eval('1')",
                "exec('x = 1')", "compile('1', 'f', 'eval')", "__import__('os')", "import yaml\nyaml.load(s)",
                "import numpy as np\nnp.load(f, allow_pickle=True)", "import pandas as pd\npd.read_pickle(p)"]
    for s in snippets:
        assert unsafe_uses(s, "snippet"), s
    assert not unsafe_uses("import yaml, re\nyaml.safe_load(s)\nre.compile('x')\nnp.load(f)\njson.loads(t)", "ok")


def test_no_pickle_eval_exec_or_unsafe_loaders_anywhere():
    sources = python_sources()
    names = {n for n, _ in sources}
    assert {"daq/layout.py", "mock_hw/emulator.py", "tools/bench_link.py"} <= names  # the scan sees the code
    found = [hit for name, src in sources for hit in unsafe_uses(src, name)]
    assert not found, found


# --- metadata --------------------------------------------------------------------------------
PLAIN_ATTRS = {"format", "format_version", "software_version", "source", "created_unix_s", "closed_unix_s",
               "complete"}
"""Root attributes stored as plain scalars; every other one is JSON text (docs/hdf5-layout.md)."""


def assert_metadata_is_plain(path: Path) -> dict:
    """Every attribute in the file is a fixed-length string or a plain number (`assert_plain_attributes`:
    no opaque or object data that a pickle could hide in); every root attribute beyond the plain
    ones is a JSON object or array. Returns the decoded JSON attributes."""
    assert_plain_attributes(path)
    decoded = {}
    with h5py.File(path, "r") as f:
        for key, value in f.attrs.items():
            if key in PLAIN_ATTRS:
                continue
            assert isinstance(value, bytes), key
            decoded[key] = json.loads(value.decode("utf-8"))
            assert isinstance(decoded[key], (dict, list)), key
    return decoded


def test_simulated_log_metadata_is_json(tmp_path):
    scene = load_scene(write_scene(tmp_path / "s.toml", scene_table(odr_hz=500.0, duration_s=0.5)))
    path = tmp_path / "sim.h5"
    simulate_to_log(scene, path, progress=False)
    attrs = assert_metadata_is_plain(path)
    assert set(attrs) >= {"rig", "scene"}
    assert RigInfo.from_dict(attrs["rig"]) == Simulator(scene).rig_info()
    assert attrs["scene"] == json.loads(json.dumps(scene.to_dict()))


def _log_with_rig(path: Path, rig) -> Path:
    with LogWriter(path, source="acquire", attrs={"rig": rig}) as w:
        w.add_event("stop")
    return path


GOOD_RIG = RigInfo(serial_number="R-1").to_dict()


@pytest.mark.parametrize("change, key", [
    ({"radius_m": [0.01, 0.01]}, "radius_m"), ({"radius_m": [0.01, -0.01, 0.01]}, "radius_m"),
    ({"accel_lsb_m_s2": "1e-6"}, "accel_lsb_m_s2"), ({"accel_lsb_m_s2": float("nan")}, "accel_lsb_m_s2"),
    ({"accel_lsb_m_s2": 0}, "accel_lsb_m_s2"), ({"encoder_cpr": 4096.5}, "encoder_cpr"),
    ({"encoder_cpr": True}, "encoder_cpr"), ({"serial_number": 7}, "serial_number"),
    ({"centre_m": [[0, 0, 0], [0, 0]]}, "centre_m"), ({"odr_hz": -1.0}, "odr_hz"), ({"extra": [1]}, "extra"),
    ({"max_rate_rad_s": float("inf")}, "max_rate_rad_s"), ({"warp_factor": 9}, "warp_factor"),
    ({"odr_hz": None}, "odr_hz"),
])
def test_a_rig_description_is_validated_on_load(tmp_path, change, key):
    path = _log_with_rig(tmp_path / "log.h5", {**GOOD_RIG, **change})
    with LogReader(path) as r:
        with pytest.raises(LogFormatError, match=rf"{re.escape(str(path))}.*'rig'.*{key}"):
            r.rig_info


def test_a_rig_description_missing_a_key_or_not_an_object_is_refused(tmp_path):
    short = dict(GOOD_RIG)
    del short["accel_lsb_m_s2"]
    for rig in (short, [1, 2, 3], "SIM-0001"):
        with LogReader(_log_with_rig(tmp_path / f"log{len(str(rig))}.h5", rig)) as r:
            with pytest.raises(LogFormatError, match="'rig'"):
                r.rig_info
    with LogReader(_log_with_rig(tmp_path / "good.h5", GOOD_RIG)) as r:
        assert r.rig_info == RigInfo(serial_number="R-1")


# --- the emulator's TCP server ---------------------------------------------------------------
def _listening_address(args: list[str], tmp_path) -> tuple[str, str]:
    """(printed URL, address the process listens on) of `rig mock` with these link options."""
    scene = write_scene(tmp_path / "s.toml", scene_table(odr_hz=500.0))
    proc = subprocess.Popen([sys.executable, "-m", "daq.cli", "mock", "--scene", str(scene), "--fast", *args],
                            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()  # printed once the socket is bound
        assert url.startswith("socket://"), proc.stderr.read() if proc.poll() is not None else url
        listening = [c for c in psutil.Process(proc.pid).net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN]
        assert len(listening) == 1
        return url, listening[0].laddr.ip
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=30)


@pytest.mark.parametrize("args", [["--tcp"], ["--tcp", ":0"], ["--tcp", "127.0.0.1:0"]])
def test_the_emulator_listens_on_loopback_by_default(tmp_path, args):
    url, ip = _listening_address(args, tmp_path)
    assert ip == "127.0.0.1" and url.startswith("socket://127.0.0.1:")


def test_the_emulator_listens_on_all_interfaces_only_when_told(tmp_path):
    _, ip = _listening_address(["--tcp", "0.0.0.0:0"], tmp_path)
    assert ip == "0.0.0.0"


# --- rig acquire and an existing log ---------------------------------------------------------
def test_acquire_never_replaces_a_log_unless_asked_and_then_only_once_complete(tmp_path):
    scene_path = fault_scene(tmp_path / "scene.toml", 4000.0)
    out = tmp_path / "run.h5"
    simulate_to_log(load_scene(scene_path).with_overrides(duration_s=0.5), out, progress=False)
    before = out.read_bytes()
    base = ["--speed", str(RATE_RAD_S), "-o", str(out), "--quiet"]
    with rig_mock(scene_path, tmp_path, "pty") as mock:
        refused = subprocess.run(rig_command("acquire", "--port", mock.url, *base, "--duration", "1"), cwd=REPO,
                                 env=rig_env(), capture_output=True, text=True, timeout=GUARD_S)
        assert refused.returncode == 2 and "file exists" in refused.stderr and "--overwrite" in refused.stderr
        assert out.read_bytes() == before

        acq = AcquireProcess(["--port", mock.url, "--speed", str(RATE_RAD_S), "-o", str(out), "--overwrite",
                              "--duration", "600"])
        try:
            # as fast as possible, 150 000 rows take the session longer than its flush interval
            acq.wait_for(lambda phase, n: phase == "recording" and n >= 150_000)
            acq.proc.send_signal(signal.SIGKILL)  # mid-run, mid-write
            acq.proc.wait()
        finally:
            acq.kill()
        assert out.read_bytes() == before  # the old log, untouched
        with LogReader(out) as log:
            assert log.complete and log.attr("source") == "sim"
        (partial,) = tmp_path.glob(".run.h5.partial-*")  # the new one was being written beside it
        with LogReader(partial) as log:
            assert not log.complete and log.attr("source") == "acquire" and log.n_samples > 0
            killed_rows = log.n_samples
        shown = subprocess.run(rig_command("inspect", str(out)), cwd=REPO, env=rig_env(), capture_output=True,
                               text=True, timeout=GUARD_S)
        assert shown.returncode == 0 and partial.name in shown.stdout and "--adopt" in shown.stdout
        adopted = subprocess.run(rig_command("recover", str(out), "--adopt", "--quiet"), cwd=REPO, env=rig_env(),
                                 capture_output=True, text=True, timeout=GUARD_S)
        assert adopted.returncode == 0, adopted.stderr
        assert not partial.exists()
        with h5py.File(out, "r") as f:  # the killed session's rows, now readable by any reader
            assert f.attrs["source"] == b"acquire" and f.attrs["complete"] == 0
            assert len(f["samples/seq"]) == killed_rows
        before = out.read_bytes()

        done = subprocess.run(rig_command("acquire", "--port", mock.url, *base, "--overwrite", "--duration", "1"),
                              cwd=REPO, env=rig_env(), capture_output=True, text=True, timeout=GUARD_S)
        assert done.returncode == 0, done.stderr
    with LogReader(out) as log:  # a complete new log replaced it
        assert log.complete and log.attr("source") == "acquire" and log.n_samples >= 4000
