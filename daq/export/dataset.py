"""A log as an `xarray.Dataset` (`daq.load_log`): every table on its own dimension, with the
exported names, CF attributes (`units`, `long_name`; `flag_masks` / `flag_meanings` for the
bit flags) and the log's root attributes."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .tables import Column, ExportSource, Table, reason_flags

CONVENTIONS = "CF-1.10"


def column_attrs(c: Column) -> dict[str, Any]:
    """CF attributes of an exported column."""
    attrs: dict[str, Any] = {"long_name": c.long_name}
    if c.units:
        attrs["units"] = c.units
    if c.name.endswith("_reason"):
        masks, meanings = reason_flags()
        attrs["flag_masks"] = np.array(masks, dtype=np.uint32)
        attrs["flag_meanings"] = meanings
    return attrs


def root_attrs(src: ExportSource) -> dict[str, Any]:
    """The file's root attributes as netCDF can hold them (structured values as JSON text)."""
    out: dict[str, Any] = {"Conventions": CONVENTIONS, "title": f"rig-bench {src.kind}: {src.path.name}",
                           "source_file": str(src.path)}
    for k, v in src.attrs.items():
        if isinstance(v, (dict, list, bool)) or v is None:
            v = json.dumps(v, sort_keys=True)
        out[k] = v
    return out


def to_dataset(src: ExportSource, tables: list[Table] | None = None):
    """The tables (all by default) as one Dataset."""
    import xarray as xr

    coords: dict = {}
    data_vars: dict = {}
    for table in tables or src.tables:
        values = src.read(table)
        for c in table.columns:
            var = xr.Variable((table.dim,), values[c.name], column_attrs(c))
            (coords if c.name == table.dim else data_vars)[c.name] = var
    return xr.Dataset(data_vars, coords, attrs=root_attrs(src))


def load_log(path: str | Path):
    """A log (`rig sim`, `rig acquire`; also one still being written) or a reprocessing output
    (`rig reprocess`) as an `xarray.Dataset`, loaded into memory. Names and units are those of
    `rig export` (docs/hdf5-layout.md): dimension `time` for the samples (`accel_x_m_s2`, ...),
    `M_time` for the estimates of method M (`M_accel_x_m_s2`, ...), `event` for the events."""
    with ExportSource(path) as src:
        return to_dataset(src)
