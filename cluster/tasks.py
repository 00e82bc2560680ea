"""Running independent tasks and collecting each one's result or error, in task order. A task's
error is caught where it ran and comes back as a `Failed` (its message and exit status), so
one failing task costs only its own result, in this process or on a cluster alike."""
from __future__ import annotations

import sys
import traceback
from dataclasses import dataclass
from typing import Any, Callable

from tqdm import tqdm

from rigcore.errors import UserError

from .backend import Pool


@dataclass(frozen=True)
class Task:
    """One unit of work: `fn(*args)`, reported as `name` (the log, the point)."""

    name: str
    fn: Callable[..., Any]
    args: tuple = ()


@dataclass(frozen=True)
class Done:
    name: str
    value: Any


@dataclass(frozen=True)
class Failed:
    name: str
    message: str
    """One line: the error (a user error's own message, else its type, message and where it was raised)."""
    exit_status: int
    """The exit status the error calls for: a UserError's (2, or its class's), 1 for anything else."""


def _failure(name: str, exc: BaseException) -> Failed:
    if isinstance(exc, UserError):
        return Failed(name, str(exc), exc.exit_status)
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" (at {where[0].filename}:{where[0].lineno})" if where else ""
    return Failed(name, f"{type(exc).__name__}: {exc}{at}", 1)


def call(task: Task) -> Done | Failed:
    """Run one task where it is (this process or a worker); its error becomes a Failed."""
    try:
        return Done(task.name, task.fn(*task.args))
    except Exception as exc:  # noqa: BLE001 - every error of a task is that task's result
        return _failure(task.name, exc)


def run_tasks(pool: Pool, tasks: list[Task], *, progress: bool = True, desc: str = "tasks", unit: str = "task",
              on_result: Callable[[int, Done | Failed], None] | None = None) -> list[Done | Failed]:
    """Every task's outcome, in the order of `tasks`, with a progress bar over the tasks;
    `on_result(index, outcome)` as each finishes (in the order they finish)."""
    outcomes: list[Done | Failed | None] = [None] * len(tasks)
    with tqdm(total=len(tasks), unit=unit, desc=desc, disable=None if progress else True, file=sys.stderr) as bar:
        for i, outcome in _outcomes(pool, tasks):
            outcomes[i] = outcome
            bar.set_postfix_str(outcome.name, refresh=False)
            bar.update()
            if on_result is not None:
                on_result(i, outcome)
    return outcomes


def _outcomes(pool: Pool, tasks: list[Task]):
    if pool.inline:
        for i, task in enumerate(tasks):
            yield i, call(task)
        return
    from distributed import as_completed

    futures = {future: i for i, future in enumerate(pool.client.map(call, tasks, pure=False))}
    try:
        for future in as_completed(futures, loop=pool.client.loop):
            i = futures[future]
            try:
                yield i, future.result()
            except Exception as exc:  # noqa: BLE001 - the task never returned: its worker died, say
                yield i, Failed(tasks[i].name, f"lost on {pool.description} ({type(exc).__name__}: {exc})", 1)
    finally:
        pool.client.cancel(list(futures))


class TasksFailed(UserError):
    """Some tasks of a command failed: the message names each with its error; the exit status
    is the worst of theirs."""

    def __init__(self, failures: list[Failed], total: int):
        super().__init__(f"{len(failures)} of {total} tasks failed: " +
                         "; ".join(f"{f.name}: {f.message}" for f in failures))
        self.exit_status = max(f.exit_status for f in failures)


def values(outcomes: list[Done | Failed]) -> list:
    """Every task's value, in order; TasksFailed if any task failed (for commands whose result
    needs every task, such as a benchmark)."""
    failures = [o for o in outcomes if isinstance(o, Failed)]
    if failures:
        raise TasksFailed(failures, len(outcomes))
    return [o.value for o in outcomes]
