"""Rewriting a log (or an estimates file) into a new file in this version's storage: what
`rig recover` does with a log left by a killed writer (which only a SWMR reader opens) or an
older format one (docs/hdf5-layout.md, "Recovery").

Every group, attribute, hard link and dataset is copied, each dataset at the length a SWMR
reader sees, so the new file holds every row the old one showed; it is written in the HDF5 1.10
file format (`layout.LIBVER`) with checksums on every chunk, and is closed, so that any HDF5
reader opens it."""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from tqdm import tqdm

from daq.layout import (
    ESTIMATES_FORMAT_NAME,
    FORMAT_NAME,
    FORMAT_VERSION,
    LIBVER,
    OLD_FORMAT_VERSIONS,
    _get_text,
    _set_text,
    open_h5,
    software_version,
    storage_options,
)
from rigcore.errors import LogFormatError, UserError

COPY_BLOCK_BYTES = 8 << 20
ROOM_RESERVE_BYTES = 1 << 20


@dataclass(frozen=True)
class Examined:
    """What a file needs."""

    format: str
    version: int
    swmr_only: bool
    """Only a SWMR reader opens it: left by a killed writer."""
    complete: bool

    @property
    def current(self) -> bool:
        """In this version's format, and closed: any HDF5 reader (1.10 on) opens it."""
        return not self.swmr_only and self.version == FORMAT_VERSION


def examine(path: Path) -> Examined:
    """The format of a rig file (a log or an estimates file); LogFormatError if it is not one."""
    f, swmr_only = open_h5(path)
    with f:
        fmt = _get_text(f.attrs, "format")
        if fmt not in (FORMAT_NAME, ESTIMATES_FORMAT_NAME):
            raise LogFormatError(f"{path}: not a rig log (attribute 'format' is {f.attrs.get('format')!r})")
        version = int(f.attrs.get("format_version", -1))
        if version != FORMAT_VERSION and version not in OLD_FORMAT_VERSIONS:
            raise LogFormatError(f"{path}: format_version {version} is not supported (this is {FORMAT_VERSION})")
        complete = bool(f.attrs.get("complete", True))  # estimates files appear only once complete
    return Examined(fmt, version, swmr_only, complete)


@dataclass(frozen=True)
class Rewritten:
    rows: dict[str, int]
    """Rows of each dataset copied, by path."""


def rewrite(src: Path, dst: Path, reason: str, progress: bool = True) -> Rewritten:
    """Copy `src` into the new file `dst` (which must not exist) in this version's storage; root
    attribute `recovered` records from what and why. UserError if the disk lacks room for it,
    LogFormatError for a damaged source. `dst` is durable (fsync) once this returns."""
    folder = dst.parent if str(dst.parent) else Path(".")
    st = os.statvfs(folder)
    need = int(1.1 * src.stat().st_size) + ROOM_RESERVE_BYTES
    if st.f_bavail * st.f_frsize < need:
        raise UserError(f"{src}: rewriting it needs {need} bytes free in {folder}, "
                        f"{st.f_bavail * st.f_frsize} are")
    f_src, _ = open_h5(src)
    rows: dict[str, int] = {}
    try:
        with f_src, h5py.File(dst, "x", libver=LIBVER) as f_dst:
            total = sum(ds.shape[0] for ds in _walk_datasets(f_src) if ds.ndim)
            with tqdm(total=total, unit="rows", unit_scale=True, disable=None if progress else True,
                      desc=f"recover {src.name}", leave=False) as bar:
                _copy_group(f_src, f_dst, {}, rows, bar)
            version = int(f_src.attrs.get("format_version", -1))
            f_dst.attrs["format_version"] = np.int64(FORMAT_VERSION)
            _set_text(f_dst.attrs, "recovered", json.dumps({
                "from": src.name, "from_format_version": version, "reason": reason,
                "software_version": software_version(), "unix_s": time.time()}, sort_keys=True))
        with open(dst, "rb") as fh:
            os.fsync(fh.fileno())
    except OSError as exc:  # a chunk that does not decode, a failed write
        dst.unlink(missing_ok=True)
        raise LogFormatError(f"{src}: cannot be rewritten ({' '.join(str(exc).split())})") from None
    except BaseException:
        dst.unlink(missing_ok=True)
        raise
    return Rewritten(rows)


def _walk_datasets(group: h5py.Group):
    for obj in group.values():
        if isinstance(obj, h5py.Group):
            yield from _walk_datasets(obj)
        elif isinstance(obj, h5py.Dataset):
            yield obj


def _copy_group(src: h5py.Group, dst: h5py.Group, copied: dict, rows: dict[str, int], bar) -> None:
    """Attributes, then members in name order; an object met again becomes a hard link."""
    _copy_attrs(src, dst)
    for name in src:
        link = src.get(name, getlink=True)
        if isinstance(link, h5py.SoftLink):
            dst[name] = h5py.SoftLink(link.path)
            continue
        if isinstance(link, h5py.ExternalLink):
            dst[name] = h5py.ExternalLink(link.filename, link.path)
            continue
        obj = src[name]
        if obj.id in copied:
            dst[name] = dst.file[copied[obj.id]]
            continue
        if isinstance(obj, h5py.Group):
            _copy_group(obj, dst.create_group(name), copied, rows, bar)
        elif isinstance(obj, h5py.Dataset):
            _copy_dataset(obj, dst, name, rows, bar)
        else:
            raise LogFormatError(f"{src.file.filename}: {obj.name} is neither a group nor a dataset")
        copied[obj.id] = dst[name].name


def _copy_dataset(ds: h5py.Dataset, parent: h5py.Group, name: str, rows: dict[str, int], bar) -> None:
    if ds.chunks is None or not ds.ndim:
        out = parent.create_dataset(name, data=ds[()])
    else:
        out = parent.create_dataset(name, shape=ds.shape, maxshape=ds.maxshape, dtype=ds.dtype, chunks=ds.chunks,
                                    **storage_options(ds.compression is not None))
        step = ds.chunks[0] * max(1, COPY_BLOCK_BYTES // max(int(np.prod(ds.chunks)) * ds.dtype.itemsize, 1))
        for a in range(0, ds.shape[0], step):
            b = min(a + step, ds.shape[0])
            out[a:b] = ds[a:b]
            bar.update(b - a)
        rows[out.name] = ds.shape[0]
    _copy_attrs(ds, out)


def _copy_attrs(src, dst) -> None:
    """Each attribute as a fixed-length UTF-8 string or a plain number (booleans as 0/1)."""
    for key in src.attrs:
        data, dtype = _plain(src.attrs[key], f"{src.file.filename}: attribute {key!r} of {src.name}")
        dst.attrs.create(key, data, dtype=dtype)


def _plain(value: Any, where: str) -> tuple[Any, Any]:
    """(data, dtype) of an attribute value that any HDF5 reader decodes."""
    if isinstance(value, str):
        value = value.encode("utf-8")
    if isinstance(value, bytes):
        return value, h5py.string_dtype("utf-8", max(len(value), 1))
    arr = np.asarray(value)
    if arr.dtype == np.bool_:
        return arr.astype(np.uint8), np.uint8
    if arr.dtype.kind in "iuf":
        return arr, arr.dtype
    raise LogFormatError(f"{where}: of type {arr.dtype}, which this version does not carry")
