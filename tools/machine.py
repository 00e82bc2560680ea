"""The machine line the benchmarks and reports print (platform, processor, core count), and the
commit a generated document was made from."""
from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path


def platform_cpus() -> str:
    """'<platform>, <processor>, <n> CPUs': how every tool names the machine it ran on."""
    return f"{platform.platform()}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"


def git_commit(root: Path) -> str:
    """The short hash of the checkout at `root`, or 'unknown' (no git, not a checkout)."""
    try:
        return subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
