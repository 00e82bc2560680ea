"""What `rig inspect` prints for a reprocessing output (`rig reprocess`): its input, methods and
parameters, and per method the number of estimates, the share valid, the time they span and the
mean of the valid ones."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from daq.layout import estimate_methods_in, read_estimates, read_estimates_attrs
from rigcore.errors import LogFormatError


def is_estimates_file(path: Path) -> bool:
    try:
        read_estimates_attrs(path)
    except LogFormatError:
        return False
    return True


def estimates_summary_lines(path: Path) -> list[str]:
    a = read_estimates_attrs(path)
    params = a.get("parameters") or {}
    lines = [f"file      {path}",
             f"source    rig reprocess   format {a.get('format')} v{a.get('format_version')}   "
             f"software {a.get('software_version')}",
             f"input     {a.get('input')}",
             "params    " + (", ".join(f"{k}={v}" for k, v in params.items()) or "defaults")
             + ("   calibrated" if "calibration" in a else "")]
    for method in estimate_methods_in(path):
        e = read_estimates(path, method)
        n, valid = len(e["t"]), e["valid"].astype(bool)
        if not n:
            lines.append(f"estimates {method}: 0")
            continue
        mean = np.mean(e["accel"][valid], axis=0) if valid.any() else np.full(3, np.nan)
        lines.append(f"estimates {method}: {n} ({valid.mean():.1%} valid)   t {e['t'][0]:.3f} .. {e['t'][-1]:.3f} s   "
                     f"mean accel ({', '.join(f'{v:+.4f}' for v in mean)}) m/s^2")
    return lines
