"""What machine a benchmark ran on: platform, CPU model, core count, library versions."""
from __future__ import annotations

import os
import platform

import numba
import numpy as np


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """JSON-able description of this machine and the software stack."""
    return {
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "threads": "one (single-threaded timing, CPU time of this process)",
    }


def machine_line(info: dict) -> str:
    """One line for chart footers and documents."""
    return (f"{info['cpu']}, {info['cpu_count']} CPUs, {info['platform']}, python {info['python']}, "
            f"numpy {info['numpy']}, numba {info['numba']}; single-threaded")
