"""Hostile input, tried with the commands alone (each `rig` command a subprocess in a folder of
its own, under a hang guard): values the wire cannot carry, scenes the model cannot compute or
would never finish, malformed options, paths that are not files, outputs that cannot be written
or would be written twice. Each gets one line and its documented exit status, and nothing is
written over, silently altered or lost; each run is a row of docs/reliability.md's probe table
(the command, what came of it, what became of the data)."""
from __future__ import annotations

import os
import shlex
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from daq.layout import LogReader
from fault_support import Probe, report_probe, rig_command, rig_env, serial_session
from mock_support import scene_table, write_scene

pytestmark = pytest.mark.timeout(300)
HANG_GUARD_S = 60.0
"""A command still running after this long hangs (the input should have been refused)."""
SCENE = {"duration_s": 1.0, "seed": 1, "rig": {"disc_rate_rad_s": 100.0, "sampling": 1000.0}}
"""A small valid scene; each probe changes one value."""


def rig(cwd: Path, *args: str) -> tuple[subprocess.CompletedProcess, float]:
    """`rig ARGS` in `cwd` as a user runs it; (the process, its wall time)."""
    t0 = time.monotonic()
    p = subprocess.run(rig_command(*args), cwd=cwd, env=rig_env(), capture_output=True, text=True,
                       timeout=HANG_GUARD_S)
    return p, time.monotonic() - t0


def scene_file(folder: Path, name: str = "scene.toml", **rig_keys) -> str:
    table = {**SCENE, "rig": {**SCENE["rig"], **rig_keys}}
    (folder / name).write_text(tomli_w.dumps(table))
    return name


def one_line(p: subprocess.CompletedProcess, status: int, *words: str) -> str:
    """The one line a refused command prints (stderr), checked: its status, its words, no traceback."""
    lines = p.stderr.strip().splitlines()
    assert p.returncode == status and len(lines) == 1, p.stderr
    assert lines[0].startswith("rig ") and ": error: " in lines[0], lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def unchanged(folder: Path, before: dict[str, bytes]) -> str:
    """'nothing written' (or 'X unchanged'), after checking that the folder is as it was."""
    assert files(folder) == before
    return f"{', '.join(before)} unchanged; nothing written" if before else "nothing written"


def command(args, given: str = "") -> str:
    return f"`{shlex.join(['rig', *args])}`" + (f" with {given}" if given else "")


def probe(order: int, args, given: str, p, kept: str, wall_s: float | None = None) -> None:
    line = (p.stderr.strip().splitlines() or p.stdout.strip().splitlines() or [""])[-1]
    after = f" after {wall_s:.1f} s" if wall_s is not None else ""
    report_probe(Probe(input=command(args, given), outcome=f"exit {p.returncode}{after}: {line}", kept=kept,
                       order=order))


# --- scenes: what the wire cannot carry, what the model cannot compute or finish -------------------
REFUSED_SCENES = [
    # (order, [rig] key, value, link option, words of the one line)
    (10, "accel_lsb_m_s2", 1e-8, "--pty", ["[rig] accel_lsb_m_s2", "int32"]),
    (11, "encoder_cpr", 2**63 - 1, "--pty", ["[rig] encoder_cpr", "4294967295"]),
    (12, "encoder_cpr", 1 << 20, "--slcan-pty", ["[rig] encoder_cpr", "CAN", "65536"]),
    (13, "serial_number", "S" * 300, "--pty", ["[rig] serial_number", "255"]),
]


@pytest.mark.parametrize("order, key, value, link, words", REFUSED_SCENES,
                         ids=[f"{r[1]}{r[3]}" for r in REFUSED_SCENES])
def test_the_emulator_refuses_what_the_wire_cannot_carry(tmp_path, order, key, value, link, words):
    name = scene_file(tmp_path, **{key: value})
    before = files(tmp_path)
    args = ["mock", "--scene", name, link]
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, name, *words)
    assert p.stdout == ""  # no link was offered
    shown = value if not isinstance(value, str) else f'"{value[:3]}..." ({len(value)} bytes)'
    probe(order, args, f"`[rig] {key} = {shown}`", p, "nothing served; " + unchanged(tmp_path, before))


def test_readings_beyond_the_full_scale_are_flagged_not_clipped_in_silence(tmp_path):
    """The centripetal term (100 rad/s at 5 mm: 50 m/s^2) beyond a 20 m/s^2 full scale: the rows
    carry the full scale and the log says the rig saturated."""
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=1000.0, start_from_rest=False,
                                                             accel_full_scale_m_s2=20.0))
    s = serial_session(scene, tmp_path, [], ["--duration", "1"])
    assert s.rc == 0, s.stderr
    with LogReader(s.log) as log:
        faults = [e for e in log.events() if e["kind"] == "fault"]
        assert any("ACCEL_SATURATED" in e["message"] for e in faults)
        accel = log.column("samples/accel")
        lsb = log.rig_info.accel_lsb_m_s2
        at_scale = np.isclose(np.abs(accel), 20.0, rtol=0, atol=lsb)
        assert at_scale.any() and np.all(np.abs(accel) <= 20.0 + lsb)
        n = log.n_samples
    report_probe(Probe(input="`rig acquire` from `rig mock` of a rig whose readings (50 m/s^2) exceed its full "
                             "scale (`[rig] accel_full_scale_m_s2 = 20`)",
                       outcome=f"exit {s.rc}: {s.stdout.strip().splitlines()[-1].replace(str(s.log), 'run.h5')}",
                       kept=f"{n} rows; {int(at_scale.any(axis=1).sum())} at the full scale, flagged: "
                            "`fault` event ACCEL_SATURATED", order=14))


MODEL_LIMITS = [
    # (order, scene change, words): would hang, or allocate without end
    (20, {"rig": {"sampling": 1e12}}, ["[rig] sampling", "1e+06"]),
    (21, {"duration_s": 1e300}, ["duration_s", "9.0072e+09"]),
    (22, {"rig": {"spin_reversal_period_s": 1e-300}}, ["[rig] spin_reversal_period_s", "0.001"]),
]


@pytest.mark.parametrize("order, change, words", MODEL_LIMITS, ids=[r[2][0] for r in MODEL_LIMITS])
def test_scenes_that_would_never_finish_are_refused(tmp_path, order, change, words):
    table = {**SCENE, **{k: v for k, v in change.items() if k != "rig"},
             "rig": {**SCENE["rig"], **change.get("rig", {})}}
    (tmp_path / "scene.toml").write_text(tomli_w.dumps(table))
    before = files(tmp_path)
    args = ["sim", "scene.toml", "-o", "run.h5"]
    p, wall_s = rig(tmp_path, *args)
    one_line(p, 2, *words)
    key, value = next(iter(change.get("rig", change).items()))
    probe(order, args, f"`{key} = {value:g}`", p, unchanged(tmp_path, before), wall_s)


def test_a_huge_spin_up_time_constant_gives_finite_rows(tmp_path):
    name = scene_file(tmp_path, spin_up_tau_s=1e308, start_from_rest=True)
    args = ["sim", name, "-o", "run.h5", "--quiet"]
    p, _ = rig(tmp_path, *args)
    assert p.returncode == 0, p.stderr
    with LogReader(tmp_path / "run.h5") as log:
        n = log.n_samples
        for column in ("samples/accel", "samples/angle", "samples/disc_rate", "truth/accel"):
            assert np.isfinite(log.column(column)).all(), column
        assert np.all(log.column("samples/disc_rate") == 0.0)  # it never spins up
    probe(23, args, "`[rig] spin_up_tau_s = 1e308`, `start_from_rest = true`", p,
          f"run.h5: {n} rows, every value finite (the discs stay at rest)")


def test_a_model_overflow_is_one_line_not_nan_rows(tmp_path):
    (tmp_path / "scene.toml").write_text(tomli_w.dumps({**SCENE, "disc": {"x": {"radius_m": 1e306}}}))
    args = ["sim", "scene.toml", "-o", "run.h5"]
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, "non-finite")
    assert not (tmp_path / "run.h5").exists()
    probe(24, args, "`[disc.x] radius_m = 1e306`", p, "nothing written")


def test_toml_nested_too_deeply_is_one_line(tmp_path):
    (tmp_path / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    args = ["sim", "deep.toml", "-o", "run.h5"]
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, "deep.toml", "nested too deeply")
    probe(25, args, "arrays nested 5000 deep", p, "nothing written")


# --- options and paths --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """A folder with run.h5 (rig sim), run.est.h5 (rig reprocess), other.h5 (another seed) and
    qt.h5 (quarter-turn sampling)."""
    d = tmp_path_factory.mktemp("logs")
    scene_file(d)
    for args in (["sim", "scene.toml", "-o", "run.h5"], ["sim", "scene.toml", "-o", "other.h5", "--seed", "2"],
                 ["reprocess", "run.h5", "--method", "quarter-turn", "-o", "run.est.h5"]):
        p, _ = rig(d, *args, "--quiet")
        assert p.returncode == 0, p.stderr
    (d / "qt.toml").write_text(tomli_w.dumps({**SCENE, "rig": {**SCENE["rig"], "sampling": "quarter-turn"}}))
    p, _ = rig(d, "sim", "qt.toml", "-o", "qt.h5", "--quiet")
    assert p.returncode == 0, p.stderr
    return d


def copy_logs(logs: Path, folder: Path, *names: str) -> None:
    for n in names:
        (folder / n).write_bytes((logs / n).read_bytes())


REFUSED_OPTIONS = [
    # (order, arguments, words); run where run.h5 and other.h5 exist
    (30, ["acquire", "--port", "/dev/no-such-rig", "--speed", "10", "--duration", "1", "-o", "new.h5",
          "--param", "junk"], ["--param", "NAME=VALUE"]),
    (31, ["sim", "scene.toml", "-o", "new.h5", "--duration", "inf"], ["duration_s"]),
    (32, ["reprocess", "run.h5", "--method", "demod", "--rate", "1e12", "-o", "new.est.h5"], ["rate_hz", "1000"]),
    (33, ["plot", "run.h5", "-o", "/proc/self/run.png"], ["cannot write"]),
    (34, ["bench", "--quick", "-o", "/proc/self/bench"], ["cannot write there"]),
    (35, ["mock", "--scene", "scene.toml", "--pty", "--fault-log", "."], ["--fault-log", "is a directory"]),
    (36, ["inspect", "folder"], ["folder: is a directory"]),
    (37, ["inspect", "loop.h5"], ["loop.h5: a loop of symlinks"]),
    (38, ["reprocess", "folder", "-o", "new.est.h5"], ["folder: is a directory"]),
    (39, ["plot", "run.h5", "--truth", "other.h5", "-o", "new.png"], ["another scene or seed"]),
]


@pytest.mark.parametrize("order, args, words", REFUSED_OPTIONS, ids=[" ".join(r[1][:2]) for r in REFUSED_OPTIONS])
def test_bad_options_and_paths_are_one_line_and_write_nothing(logs, tmp_path, order, args, words):
    copy_logs(logs, tmp_path, "run.h5", "other.h5")
    scene_file(tmp_path)
    (tmp_path / "folder").mkdir()
    (tmp_path / "folder" / "x").write_text("a file in a folder")
    os.symlink("loop.h5", tmp_path / "loop.h5")
    before = files(tmp_path)
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, *words)
    probe(order, args, "", p, unchanged(tmp_path, before))


@pytest.mark.parametrize("speed", [["--speeds", "-100,100,100"], ["--speed", "-1e9"]])
def test_negative_numbers_are_values_not_options(tmp_path, speed):
    """They reach the link (which does not exist here), instead of 'expected one argument'."""
    args = ["acquire", "--port", "/dev/no-such-rig", *speed, "--duration", "1", "-o", "run.h5"]
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, "/dev/no-such-rig: cannot open")
    probe(40 + (speed[0] == "--speed"), args, "", p, "nothing written")


def test_two_inputs_are_never_written_to_one_output(logs, tmp_path):
    for folder in ("a", "b", "out"):
        (tmp_path / folder).mkdir()
    copy_logs(logs, tmp_path / "a", "run.h5")
    copy_logs(logs, tmp_path / "b", "run.h5")
    before = files(tmp_path)
    args = ["reprocess", "a/run.h5", "b/run.h5", "-o", "out"]
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, "a/run.h5 and b/run.h5 would both be written to out/run.est.h5")
    probe(42, args, "", p, unchanged(tmp_path, before).replace("unchanged; nothing written", "unchanged; out/ empty"))


@pytest.mark.parametrize("target, written", [("pictures", "pictures/run.png"), ("run", "run.png")])
def test_plot_writes_the_file_it_names(logs, tmp_path, target, written):
    copy_logs(logs, tmp_path, "run.h5")
    if target == "pictures":
        (tmp_path / "pictures").mkdir()
    args = ["plot", "run.h5", "-o", target]
    p, _ = rig(tmp_path, *args)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"{written}: ")
    assert (tmp_path / written).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(files(tmp_path)) == sorted(["run.h5", written])
    probe(43 + (target == "run"), args, "an existing folder `pictures`" if target == "pictures" else "", p,
          f"{written} written, as printed")


def test_a_silent_port_says_what_was_tried_and_for_how_long(tmp_path):
    master, slave = os.openpty()  # a port where nothing answers
    try:
        args = ["acquire", "--port", os.ttyname(slave), "--speed", "10", "--duration", "1", "-o", "run.h5"]
        p, wall_s = rig(tmp_path, *args)
    finally:
        os.close(slave)
        os.close(master)
    line = one_line(p, 2, "no reply to HELLO within 1.0 s, sent 4 times", "s in all")
    assert not (tmp_path / "run.h5").exists()
    report_probe(Probe(input="`rig acquire --port PTY ...` where nothing answers", kept="nothing written",
                       outcome=f"exit 2 after {wall_s:.1f} s: {line}", order=45))


# --- a newcomer's first commands -----------------------------------------------------------------
def test_bench_does_not_replace_an_earlier_run_without_overwrite(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "results.json").write_text('["an earlier run"]')
    before = files(tmp_path)
    args = ["bench", "--quick", "-o", "out"]
    p, _ = rig(tmp_path, *args)
    one_line(p, 2, "out/results.json: file exists", "--overwrite")
    probe(50, args, "`out/results.json` from an earlier run", p, unchanged(tmp_path, before))


@pytest.mark.parametrize("name, words", [("run.est.h5", ["estimates quarter-turn:", "/run.h5\n"]),
                                         ("qt.h5", ["quarter-turn sampling"])])
def test_inspect_reads_estimates_files_and_quarter_turn_logs(logs, name, words):
    args = ["inspect", name]
    p, _ = rig(logs, *args)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    for w in words:
        assert w in p.stdout, p.stdout
    assert "odr 0 Hz" not in p.stdout and "np.bytes_" not in p.stdout
    line = next(ln for ln in p.stdout.splitlines() if words[0] in ln)
    report_probe(Probe(input=command(args), outcome=f"exit 0: `{line.strip()}`", kept="read only",
                       order=51 + (name == "qt.h5")))
