"""Acquisition sessions, the HDF5 log layout and the `rig` command. For notebooks:
`daq.load_log(path)` returns a log as an `xarray.Dataset` (docs/hdf5-layout.md)."""
from __future__ import annotations

__all__ = ["load_log"]


def __getattr__(name: str):
    # imported on first use: xarray is not needed by the `rig` command's other work
    if name == "load_log":
        from daq.export.dataset import load_log

        return load_log
    raise AttributeError(f"module 'daq' has no attribute {name!r}")
