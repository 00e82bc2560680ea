"""Writers of the export formats, chosen by the output's suffix (as python-can's Logger does):
`.mcap` (Foxglove: JSON messages with JSON schemas, log times from the device clock),
`.parquet` and `.csv` (one table, one row per table row), `.nc` (every table, CF attributes)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np

from .dataset import root_attrs, to_dataset
from .tables import Column, ExportSource, Table, device_times

CHUNK_ROWS = 65536
Progress = Callable[[int], None]
"""Told how many more rows were written."""


def _arrow_schema(src: ExportSource, table: Table):
    import pyarrow as pa

    types = {"f8": pa.float64(), "i8": pa.int64(), "i4": pa.int32(), "u1": pa.uint8(), "u4": pa.uint32(),
             "str": pa.string()}
    fields = [pa.field(c.name, types[c.dtype], metadata={"units": c.units, "long_name": c.long_name})
              for c in table.columns]
    meta = {"table": table.name, "dimension": table.dim, **{k: str(v) for k, v in root_attrs(src).items()}}
    return pa.schema(fields, metadata=meta)


def _arrow_batches(src: ExportSource, table: Table, progress: Progress):
    import pyarrow as pa

    schema = _arrow_schema(src, table)
    for chunk in src.iter_chunks(table, CHUNK_ROWS):
        batch = pa.record_batch([pa.array(chunk[f.name], type=f.type) for f in schema], schema=schema)
        yield batch
        progress(batch.num_rows)


def write_parquet(src: ExportSource, tables: list[Table], out: Path, progress: Progress) -> None:
    import pyarrow.parquet as pq

    (table,) = tables
    with pq.ParquetWriter(out, _arrow_schema(src, table), compression="zstd") as w:
        for batch in _arrow_batches(src, table, progress):
            w.write_batch(batch)


def write_csv(src: ExportSource, tables: list[Table], out: Path, progress: Progress) -> None:
    import pyarrow.csv as pc

    (table,) = tables
    with pc.CSVWriter(out, _arrow_schema(src, table)) as w:
        for batch in _arrow_batches(src, table, progress):
            w.write_batch(batch)


def write_netcdf(src: ExportSource, tables: list[Table], out: Path, progress: Progress) -> None:
    ds = to_dataset(src, tables)
    encoding = {name: {"zlib": True, "complevel": 1} for name, v in ds.variables.items() if v.dtype.kind in "fiu"}
    ds.to_netcdf(out, engine="h5netcdf", encoding=encoding)
    progress(sum(t.n_rows for t in tables))


# -- MCAP ------------------------------------------------------------------------------------
def json_schema(table: Table) -> dict:
    """A JSON schema of one message per row: Foxglove plots its numeric fields."""
    kinds = {"f8": "number", "i8": "integer", "i4": "integer", "u1": "integer", "u4": "integer", "str": "string"}

    def prop(c: Column) -> dict:
        p = {"type": [kinds[c.dtype], "null"] if c.dtype == "f8" else kinds[c.dtype],
             "description": c.long_name + (f" [{c.units}]" if c.units else "")}
        return p

    return {"title": f"rig_bench.{table.name}", "type": "object",
            "description": f"one {table.name} row of a rig-bench log; null where the log holds NaN",
            "properties": {c.name: prop(c) for c in table.columns}}


def topic(table: Table) -> str:
    return f"/estimates/{table.method}" if table.method is not None else f"/{table.name}"


def _json_values(v: np.ndarray) -> list[str]:
    """A column as JSON texts: numbers in shortest round-trip form, null for NaN (JSON has none)."""
    if v.dtype.kind == "f":
        out = list(map(float.__repr__, v.astype(np.float64).tolist()))
        for i in np.flatnonzero(~np.isfinite(v)).tolist():
            out[i] = "null"
        return out
    if v.dtype.kind in "iub":
        return list(map(int.__repr__, v.astype(np.int64).tolist()))
    return [json.dumps(x) for x in v.tolist()]


def device_times_of_events(src: ExportSource, events: dict[str, np.ndarray]) -> np.ndarray:
    """Each event's device time: its own, or the device time at its host time (see `device_times`)."""
    log = src.log
    n = min(len(log.column("batches/host_time")), len(log.column("batches/first_row")))
    first_row = log.column("batches/first_row", 0, n)
    keep = first_row < log.n_samples
    batch_t = log.column("samples/t", 0, log.n_samples)[first_row[keep]]
    return device_times(events["event_time"], events["event_host_time"], log.column("batches/host_time", 0, n)[keep],
                        batch_t)


def write_mcap(src: ExportSource, tables: list[Table], out: Path, progress: Progress) -> None:
    from mcap.writer import CompressionType, Writer

    with open(out, "wb") as stream:
        w = Writer(stream, compression=CompressionType.ZSTD)
        w.start(profile="", library="rig-bench")
        w.add_metadata("rig-bench", {k: str(v) for k, v in root_attrs(src).items()})
        for table in tables:
            schema_id = w.register_schema(f"rig_bench.{table.name}", "jsonschema",
                                          json.dumps(json_schema(table)).encode())
            channel_id = w.register_channel(topic(table), "json", schema_id,
                                            metadata={"dimension": table.dim})
            seq = 0
            template = "{" + ",".join(f'"{c.name}":%s' for c in table.columns) + "}"  # a JSON object per row
            for chunk in src.iter_chunks(table, CHUNK_ROWS):
                if table.name == "events":
                    times = device_times_of_events(src, chunk)
                else:
                    times = np.asarray(chunk[table.time_column], dtype=np.float64)
                log_ns = np.rint(np.maximum(np.nan_to_num(times, nan=0.0), 0.0) * 1e9).astype(np.uint64).tolist()
                cols = [_json_values(chunk[c.name]) for c in table.columns]
                for i, row in enumerate(zip(*cols)):
                    w.add_message(channel_id, log_time=log_ns[i], data=(template % row).encode(),
                                  publish_time=log_ns[i], sequence=seq)
                    seq += 1
                progress(len(log_ns))
        w.finish()


WRITERS = {".mcap": write_mcap, ".parquet": write_parquet, ".csv": write_csv, ".nc": write_netcdf}
ONE_TABLE = {".parquet", ".csv"}
"""Formats of one table per file (the others hold every table)."""
