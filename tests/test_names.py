"""One name per quantity (docs/architecture.md, "Units and conventions"): the names a disc's rate
went by before are gone from the project's code and docs; only the calibration reader keeps the
former file key, to read old files."""
from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FORMER = re.compile(r"\b(speeds_rad_s|rates_rad_s|targets_rad_s|target_rad_s|set_speeds|default_speeds|speed_levels)\b")
KEPT = {("daq/calfile.py", 'FORMER_FIT_KEY = "speeds_rad_s"'),
        ("docs/architecture.md", "rates `speeds_rad_s`: it is still read.")}
"""(file, line): where a former name must stay (the reader of old calibration files, and its note)."""


def _project_files():
    for pattern in ("*/**/*.py", "*.md", "docs/**/*.md", "scripts/*", "scenes/*.toml"):
        for path in REPO.glob(pattern):
            rel = path.relative_to(REPO).as_posix()
            if path.is_file() and not rel.startswith((".venv/", "tests/", "build/")) and ".egg-info" not in rel:
                yield rel, path


def test_a_disc_rate_has_one_name():
    found = [f"{rel}:{i}: {line.strip()}" for rel, path in _project_files()
             for i, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
             if FORMER.search(line) and (rel, line.strip()) not in KEPT]
    assert not found, "former names of the disc rate:\n" + "\n".join(found)
