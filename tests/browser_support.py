"""Helpers for the browser tests: Debian's Chromium (installed with apt-get where it is missing,
as CI can), driven by Playwright from pip with that executable (never Playwright's own browser
download), and checks on screenshots."""
from __future__ import annotations

import fcntl
import io
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
LAUNCH_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]
"""Flags that work here: the background-networking ones keep Chromium off the closed network."""
APT_TIMEOUT_S = 900.0
INSTALL_LOCK = Path(tempfile.gettempdir()) / "rig-bench-chromium-install.lock"
"""Test workers install one at a time (apt holds a lock of its own and fails the second)."""


class ChromiumUnavailable(Exception):
    """Debian's Chromium is missing and apt-get cannot install it here (the reason says why)."""


def install_chromium() -> Path:
    """/usr/bin/chromium, installed from Debian's packages if missing. ChromiumUnavailable where
    apt-get cannot be used; RuntimeError if the install itself fails."""
    if CHROMIUM.exists():
        return CHROMIUM
    apt = shutil.which("apt-get")
    if apt is None:
        raise ChromiumUnavailable("no /usr/bin/chromium and no apt-get to install Debian's chromium package")
    if os.geteuid() != 0:
        raise ChromiumUnavailable("no /usr/bin/chromium, and apt-get needs root to install Debian's chromium package")
    with open(INSTALL_LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not CHROMIUM.exists():
            env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
            for cmd in ([apt, "update", "-q"], [apt, "install", "-y", "-q", "--no-install-recommends", "chromium"]):
                done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=APT_TIMEOUT_S)
                if done.returncode != 0:
                    raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()[-500:]}")
    if not CHROMIUM.exists():
        raise RuntimeError("apt-get installed chromium but /usr/bin/chromium is missing")
    return CHROMIUM


def ensure_chromium() -> Path:
    """`install_chromium` for a test: skipped (saying why) only where apt-get cannot be used."""
    try:
        return install_chromium()
    except ChromiumUnavailable as exc:
        pytest.skip(str(exc))
    except RuntimeError as exc:
        pytest.fail(str(exc))


@contextmanager
def chromium_browser(tmp_path: Path, executable: Path | None = None):
    """A headless Debian Chromium under Playwright, with a new profile folder."""
    executable = executable or ensure_chromium()
    from playwright.sync_api import sync_playwright

    profile = tmp_path / "chromium-profile"
    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(profile), executable_path=str(executable), headless=True, args=LAUNCH_FLAGS,
            viewport={"width": 1400, "height": 1000})
        _lower_priority()
        try:
            yield context
        finally:
            context.close()


def _lower_priority() -> None:
    """The test's Chromium (its zygote included, so the renderers forked later too) at the lowest
    CPU priority: on a busy machine the browser must not starve the session it watches (the rig's
    watchdog stops a host that is silent for 500 ms)."""
    import psutil

    for p in psutil.Process().children(recursive=True):
        try:
            if "chrom" in p.name():
                p.nice(19)
        except psutil.Error:
            pass  # gone already


def image(png: bytes) -> np.ndarray:
    """A screenshot as an (H, W, 3) float array in [0, 1]."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64) / 255.0


def drawn_fraction(img: np.ndarray) -> float:
    """Fraction of pixels that are not the page's plain background (near white)."""
    return float(np.mean(img.min(axis=2) < 0.9))


def colours(img: np.ndarray) -> int:
    """Distinct colours (quantised to 5 bits a channel): a blank or one-tone page has few."""
    q = (img * 31).astype(np.int32)
    return len(np.unique(q[..., 0] * 1024 + q[..., 1] * 32 + q[..., 2]))
