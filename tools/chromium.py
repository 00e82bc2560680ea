"""Debian's Chromium (installed with apt-get where it is missing, as CI can), driven by Playwright
from pip with that executable: Playwright's own browser download does not work on these machines.
Used by the browser tests and by the README's screenshot of the live page."""
from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

CHROMIUM = Path("/usr/bin/chromium")
LAUNCH_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]
"""Flags that work here: the background-networking ones keep Chromium off the closed network."""
APT_TIMEOUT_S = 900.0
INSTALL_LOCK = Path(tempfile.gettempdir()) / "rig-bench-chromium-install.lock"
"""Installs run one at a time (apt holds a lock of its own and fails the second)."""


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


@contextmanager
def chromium_browser(profile: Path, executable: Path) -> Iterator:
    """A headless Chromium under Playwright (a browser context), its profile in the new folder `profile`."""
    from playwright.sync_api import sync_playwright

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
    """This process's Chromium (its zygote included, so the renderers forked later too) at the
    lowest CPU priority: on a busy machine the browser must not starve the session it watches
    (the rig's watchdog stops a host that is silent for 500 ms)."""
    import psutil

    for p in psutil.Process().children(recursive=True):
        try:
            if "chrom" in p.name():
                p.nice(19)
        except psutil.Error:
            pass  # gone already
