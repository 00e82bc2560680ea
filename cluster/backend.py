"""Opening where tasks run: nothing to open in this process (`-j 1`), a Dask `LocalCluster` of
one-thread worker processes for `-j N`, or a client of a running Dask scheduler (`--scheduler`).
Dask is imported only for the latter two: it is the optional extra `rig-bench[cluster]`."""
from __future__ import annotations

import contextlib
import importlib
import logging
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

from rigcore.errors import UserError

INSTALL_HINT = "pip install 'rig-bench[cluster]' (or: pip install 'dask[distributed]')"
CONNECT_TIMEOUT_S = 60.0
"""How long a client tries to reach a scheduler before giving up."""
LOCAL_WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
"""Dask settings of -j N's workers: no statistical profiler (it interrupts the task's thread
every 10 ms to sample its stack, for the dashboard's profile page alone)."""
SAME_VERSIONS = ("rig-bench", "numpy", "numba", "scipy", "h5py")
"""Packages whose versions decide the results bit for bit: a worker must have the client's."""


@dataclass(frozen=True)
class Where:
    """Where the tasks of a command run."""

    scheduler: str | None = None
    """A Dask scheduler: its address (tcp://HOST:PORT) or its scheduler file; None: this machine."""
    jobs: int = 1
    """Worker processes on this machine (1: the tasks run in this process, no Dask)."""

    def __post_init__(self) -> None:
        if self.jobs < 1:
            raise UserError("-j must be at least 1")
        if self.scheduler is not None and self.jobs != 1:
            raise UserError("-j and --scheduler exclude each other (the cluster's workers set the parallelism)")

    @property
    def inline(self) -> bool:
        return self.scheduler is None and self.jobs == 1


@dataclass
class Pool:
    """An open backend: `client` is a dask.distributed Client, or None for this process."""

    client: Any = None
    description: str = "this process"

    @property
    def inline(self) -> bool:
        return self.client is None


def _distributed(what: str):
    """The dask.distributed module, or a UserError saying how to install it."""
    try:
        return importlib.import_module("distributed")
    except ImportError:
        raise UserError(f"{what} runs on Dask distributed, which is not installed: {INSTALL_HINT}") from None


def _client_of(distributed, scheduler: str):
    path = Path(scheduler)
    kwargs: dict[str, Any] = {"timeout": CONNECT_TIMEOUT_S, "set_as_default": False}
    if path.is_file():
        kwargs["scheduler_file"] = str(path)
    elif "://" in scheduler or (":" in scheduler and "/" not in scheduler):
        kwargs["address"] = scheduler
    else:
        raise UserError(f"--scheduler {scheduler}: neither a scheduler file nor an address (tcp://HOST:PORT)")
    try:
        return distributed.Client(**kwargs)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UserError(f"--scheduler {scheduler}: cannot reach the scheduler ({exc})") from None


def check_versions(client) -> None:
    """Refuse workers whose versions of SAME_VERSIONS differ from this process's: their results
    could differ in the last bit (workers that join later are not checked)."""
    mine = _versions(list(SAME_VERSIONS))
    theirs = client.run(_versions, list(SAME_VERSIONS))
    for worker, versions in sorted(theirs.items()):
        for name, version in versions.items():
            if version != mine[name]:
                raise UserError(f"worker {worker} has {name} {version}, this machine {mine[name]}: install the same "
                                "versions everywhere (results must not depend on where a task ran)")


def _versions(names: list[str]) -> dict[str, str | None]:
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


@contextlib.contextmanager
def connect(where: Where, *, n_tasks: int, what: str) -> Iterator[Pool]:
    """The backend for `n_tasks` tasks of the command `what` (named in the install hint): this
    process for -j 1 or a single task, else Dask (a LocalCluster of min(jobs, n_tasks) one-thread
    worker processes, or the cluster of `where.scheduler`). Closed on exit."""
    if where.scheduler is None and min(where.jobs, n_tasks) <= 1:
        yield Pool()
        return
    if where.scheduler is None:
        with local_cluster(min(where.jobs, n_tasks), what=f"{what} -j {where.jobs}") as pool:
            yield pool
        return
    distributed = _distributed(f"{what} --scheduler")
    with _client_of(distributed, where.scheduler) as client:
        check_versions(client)
        yield Pool(client, f"the cluster of {client.scheduler.address}")


@contextlib.contextmanager
def local_cluster(n_workers: int, *, what: str) -> Iterator[Pool]:
    """A Dask LocalCluster of `n_workers` one-thread worker processes on 127.0.0.1 (its
    scheduler's HTTP server on a free port) and its client; `what` is named in the install hint."""
    distributed = _distributed(what)
    import dask

    with dask.config.set(LOCAL_WORKER_CONFIG), \
            distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                     dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR) as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        yield Pool(client, f"{n_workers} worker process{'es' if n_workers > 1 else ''}")
