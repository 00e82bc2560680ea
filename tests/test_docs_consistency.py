"""What the README and docs say against what the repository holds: the Python version against
pyproject and the standard library the code needs (and the bootstrap refusing an older Python),
every shipped scene listed in docs/scenes.md, no machine's absolute paths in the docs and
scripts (the shared data is `../shared/...`), the flush interval the docs give against the
code's, and the exit statuses of `rig acquire` in one table that matches the code's."""
from __future__ import annotations

import inspect
import os
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

from daq.layout import LogWriter
from daq.session import recorder, runner
from rigcore.errors import LogLost, UserError

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
PACKAGES = ("rigcore", "daq", "drivers", "estimator", "mock_hw")
ADDED_IN = {"tomllib": (3, 11)}
"""Standard-library modules newer than some Pythons, and the version that brought them."""


TEXTS = sorted({*DOCS, *(p for p in (REPO / "scripts").iterdir() if p.is_file()), *(REPO / "tools").rglob("*.py"),
                *(REPO / "scenes").glob("*.toml")})
"""The documents, scripts (and the tools they run) and scenes a user reads or runs."""


def test_the_readme_gives_the_python_that_pyproject_requires_and_the_code_needs():
    required = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["requires-python"]
    (minor,) = re.findall(r">=\s*3\.(\d+)", required)
    claims = set(re.findall(r"Python 3\.(\d+)\+", (REPO / "README.md").read_text()))
    assert claims == {minor}, (claims, required)
    for module, version in ADDED_IN.items():
        users = [p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")
                 if re.search(rf"^\s*import {module}\b|^\s*from {module} import", p.read_text(), re.M)]
        if users:
            assert (3, int(minor)) >= version, f"{users[0]} imports {module}, new in Python {version}"


def test_the_bootstrap_refuses_an_older_python_with_one_line(tmp_path):
    """A copy of the bootstrap beside a project without a .venv, given a Python 3.10 stand-in."""
    (tmp_path / "scripts").mkdir()
    shutil.copy(REPO / "scripts" / "bootstrap.sh", tmp_path / "scripts")
    (tmp_path / "pyproject.toml").write_text("")
    old = tmp_path / "python3.10"
    old.write_text("#!/bin/sh\n[ \"$1\" = --version ] && echo 'Python 3.10.13' && exit 0\nexit 1\n")
    old.chmod(0o755)
    p = subprocess.run(["bash", "-c", f"source {tmp_path}/scripts/bootstrap.sh"], capture_output=True, text=True,
                       env={**os.environ, "PYTHON": str(old)})
    assert p.returncode == 2 and not (tmp_path / ".venv").exists()
    (line,) = p.stderr.strip().splitlines()
    assert "needs Python 3.11 or newer" in line and "Python 3.10.13" in line and "PYTHON=" in line


def test_docs_scenes_lists_every_shipped_scene():
    listed = set(re.findall(r"^\| `([\w.-]+\.toml)` \|", (REPO / "docs" / "scenes.md").read_text(), re.M))
    shipped = {p.name for p in (REPO / "scenes").glob("*.toml")}
    assert listed == shipped


@pytest.mark.parametrize("path", TEXTS, ids=lambda p: str(p.relative_to(REPO)))
def test_no_absolute_machine_paths(path):
    text = path.read_text(encoding="utf-8", errors="replace")
    found = re.findall(r"(?<![\w.])/(?:work|home|root|Users|tmp/pytest-of-\w+)/[^\s`'\")]*", text)
    assert found == [], f"{path.relative_to(REPO)}: {found[:3]} (refer to ../shared/... instead)"


def test_the_flush_intervals_the_docs_give_are_the_codes():
    """docs/acquisition.md gives `rig acquire`'s interval; docs/hdf5-layout.md the writer's default
    and `rig acquire`'s, each the code's (they once said 0.25 s and 0.5 s of the same thing)."""
    acquisition = " ".join((REPO / "docs" / "acquisition.md").read_text().split())
    layout = " ".join((REPO / "docs" / "hdf5-layout.md").read_text().split())
    session = re.search(r"The session flushes every ([\d.]+) s", acquisition)
    default = re.search(r"`LogWriter`'s default ([\d.]+) s", layout)
    acquire = re.search(r"`rig acquire` flushes on a timer of its own every ([\d.]+) s", layout)
    assert session and default and acquire, "the flush intervals are no longer stated where this test looks"
    assert float(session[1]) == float(acquire[1]) == recorder.FLUSH_INTERVAL_S
    assert float(default[1]) == inspect.signature(LogWriter).parameters["flush_interval_s"].default


def test_the_exit_statuses_of_rig_acquire_are_in_one_table_that_matches_the_code():
    text = (REPO / "docs" / "acquisition.md").read_text()
    section = text.split("## Exit statuses", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| ([\d, ]+) \|", section, re.M)
    statuses = {int(s) for row in rows for s in row.split(",")}
    code = {runner.EXIT_COMPLETED, runner.EXIT_ENDED_EARLY, runner.EXIT_LOSS, UserError.exit_status,
            LogLost.exit_status, 128 + 2, 128 + 15}
    assert statuses == code
    assert text.count("## Exit statuses") == 1
