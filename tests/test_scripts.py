"""The scripts under scripts/ only bootstrap the venv and call a module: their Python lives in
packages (`tools/`, `bench/`) where the linters, the import check and the duplicate finder see
it. A script may feed Python a here-document of at most 30 lines; every module a script runs
exists; each tool answers --help and refuses a bad argument with a one-line usage error."""
from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path

import pytest

from test_method_registry import _method_name_comparisons

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (REPO / "scripts").iterdir() if p.is_file())
MAX_HEREDOC_LINES = 30
HEREDOC = re.compile(r"<<-?\s*(['\"]?)(\w+)\1")
HELPERS = ("__init__", "machine", "args", "chromium")
"""Modules of tools/ that no script runs."""
TOOLS = sorted(p.stem for p in (REPO / "tools").glob("*.py") if p.stem not in HELPERS)
TOOLS.append("paper_figures.__main__")


def python_heredocs(text: str) -> list[tuple[int, int]]:
    """(line number, lines of Python) of every here-document fed to a Python interpreter."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        m = HEREDOC.search(line)
        if not m or not re.search(r"python|\$\{?PY\b", line[:m.start()]):
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == m.group(2)), len(lines))
        out.append((i + 1, end - i - 1))
    return out


def is_python_file(text: str) -> bool:
    return text.startswith("#!") and "python" in text.splitlines()[0]


def test_the_check_counts_python_here_documents():
    body = "\n".join(f"x{i} = {i}" for i in range(31))
    script = (f'#!/usr/bin/env bash\nexec "$PY" - "$@" <<\'EOF\'\n{body}\nEOF\n'
              f"cat <<EOF\nnot python\nEOF\n.venv/bin/python - <<-END\nprint(1)\nEND\n")
    assert python_heredocs(script) == [(2, 31), (38, 1)]
    assert is_python_file("#!/usr/bin/env python3\nprint(1)\n") and not is_python_file("#!/usr/bin/env bash\n")


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_no_script_holds_more_than_a_few_lines_of_python(script):
    text = script.read_text(encoding="utf-8")
    assert not is_python_file(text), f"{script.name} is a Python program: move it into a module"
    long = [(line, n) for line, n in python_heredocs(text) if n > MAX_HEREDOC_LINES]
    assert long == [], f"{script.name}: here-documents of Python (line, lines) longer than {MAX_HEREDOC_LINES}"


def test_every_module_a_script_runs_exists():
    modules = {m for p in SCRIPTS for m in re.findall(r"-m\s+([\w.]+)", p.read_text(encoding="utf-8"))}
    assert {"tools.bench_link", "tools.paper_figures", "bench.maps", "pytest"} <= modules
    assert [m for m in sorted(modules) if importlib.util.find_spec(m) is None] == []


@pytest.mark.parametrize("tool", TOOLS)
def test_each_tool_answers_help(tool, capsys):
    main = importlib.import_module(f"tools.{tool}").main
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("tool, argv, words", [
    ("bench_sim", ["fast", "x.toml"], "SECONDS_OF_SCENE_TIME"),
    ("bench_sim", ["-3"], "must be > 0"),
    ("bench_codec", ["many"], "expected a whole number"),
    ("bench_codec", ["1000", "0"], "must be >= 1"),
    ("bench_link", ["0"], "must be > 0"),
    ("link_table", ["--seconds", "0"], "must be > 0"),
    ("bench_estimators", ["ten"], "expected a number"),
    ("bench_statespace", ["--seconds", "0"], "must be > 0"),
    ("bench_acquire", ["--method", "smoother"], "invalid choice"),
    ("soak", ["--minutes", "-1"], "must be > 0"),
    ("estimator_accuracy", ["--quick"], "unrecognized arguments"),
    ("calibration_table", ["--write"], "unrecognized arguments"),
])
def test_a_bad_argument_is_a_one_line_usage_error(tool, argv, words, capsys):
    main = importlib.import_module(f"tools.{tool}").main
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("usage: scripts/") and words in err[-1]
    assert [line for line in err if "error" in line] == [err[-1]]  # the usage, then one line


def test_bench_acquire_offers_the_methods_that_run_live():
    from estimator import Inputs, method_specs
    from tools.bench_acquire import live_methods

    assert live_methods() == [s.name for s in method_specs() if s.causal and s.inputs is Inputs.DISCS]
    assert "quarter-turn" in live_methods() and "strapdown" not in live_methods()


def test_no_tool_branches_on_a_method_name():
    modules = sorted((REPO / "tools").rglob("*.py"))
    assert len(modules) > 10
    assert [hit for p in modules for hit in _method_name_comparisons(p)] == []


def test_bench_sim_runs_a_short_scene(capsys):
    from tools.bench_sim import main

    assert main(["0.2", str(REPO / "scenes" / "white-noise-4k.toml")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("machine: ") and "x real time" in out[1]
    row = out[2].split()
    assert row[:4] == ["white-noise-4k.toml", "4000/s", "0.2", "800"] and row[-1] in ("ok", "TARGET")
