"""`rig reprocess` as tasks: one per log, or per span of a log where its methods allow it, run
where -j/--scheduler say (docs/cluster.md). The outputs of the logs that succeed are kept; each
failure is reported with its log; a log's spans are joined into its one output."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from cluster import Done, Failed, Pool, Task, Where, connect, run_tasks
from daq.layout import concat_estimates
from daq.spans import Restarts, cut_rows, part_path
from rigcore.errors import UserError

COMMAND = "rig reprocess"


@dataclass(frozen=True)
class LogJob:
    """One input log and its output, as the user named them, and its spans (None: whole)."""

    src: Path
    dst: Path
    spans: list[tuple[int, int]] | None = None

    @property
    def parts(self) -> list[Path]:
        """The files the spans write before they are joined (none for a whole log)."""
        return [part_path(self.dst.absolute(), k) for k in range(len(self.spans or []))]


def note(command: str, message: str) -> None:
    """A line on stderr that does not break a progress bar."""
    tqdm.write(f"{command}: {message}", file=sys.stderr)


def spans_of(src: Path, rules: list[Restarts] | None, span_s: float | None) -> list[tuple[int, int]] | None:
    """The spans of one log, or None for one task over the whole log (no rules, a short log, or
    a log that cannot be read here: its task then says why)."""
    if rules is None:
        return None
    try:
        spans = cut_rows(src, rules, span_s)
    except UserError:
        return None
    return spans if len(spans) > 1 else None


def _tasks(jobs: list[LogJob], work: Callable, inline: bool, overwrite: bool, progress: bool) -> list[Task]:
    """`work(src, dst, options)` for every log or span; options for `reprocess_file`."""
    tasks = []
    for job in jobs:
        src, dst = job.src.absolute(), job.dst.absolute()
        if job.spans is None:
            tasks.append(Task(str(job.src), work,
                              (src, dst, {"overwrite": overwrite, "progress": inline and progress})))
            continue
        for k, (rows, part) in enumerate(zip(job.spans, job.parts)):
            tasks.append(Task(f"{job.src} rows {rows[0]}-{rows[1]}", work, (src, part, {
                "overwrite": True, "progress": inline and progress, "rows": rows, "verify": k == 0})))
    return tasks


def named(failure: Failed, src: Path) -> str:
    """The failure's message, starting with the log's name unless it already names the log."""
    if str(src.absolute()) in failure.message or str(src) in failure.message:
        return failure.message
    return f"{src}: {failure.message}"


def n_tasks(jobs: list[LogJob]) -> int:
    return sum(len(job.spans or [None]) for job in jobs)


def run_jobs(pool: Pool, jobs: list[LogJob], work: Callable, *, overwrite: bool,
             progress: bool) -> list[dict[str, int] | Failed]:
    """Every job's tasks on `pool`, its spans joined: per job, the estimates written per method
    or its (first) failure; warnings, and failures among several logs, are said as they come."""
    owner = [i for i, job in enumerate(jobs) for _ in (job.spans or [None])]
    tasks = _tasks(jobs, work, pool.inline, overwrite, progress)

    def said(i: int, outcome: Done | Failed) -> None:
        if isinstance(outcome, Done):
            for warning in outcome.value[1]:
                note(COMMAND, f"warning: {warning}")
        elif len(jobs) > 1:
            note(COMMAND, f"error: {named(outcome, jobs[owner[i]].src)}")

    try:
        outcomes = run_tasks(pool, tasks, progress=progress and len(tasks) > 1, desc=COMMAND, unit="task",
                             on_result=said)
    except BaseException:  # interrupted: no log of spans gets joined
        for job in jobs:
            for part in job.parts:
                part.unlink(missing_ok=True)
        raise
    results: list[dict[str, int] | Failed] = []
    for i, job in enumerate(jobs):
        mine = [o for o, who in zip(outcomes, owner) if who == i]
        bad = [o for o in mine if isinstance(o, Failed)]
        try:
            if not bad:
                results.append(concat_estimates(job.parts, job.dst.absolute(), overwrite=overwrite) if job.parts
                               else mine[0].value[0])
        except UserError as exc:  # joining the spans failed: the disk is full, say
            bad = [Failed(str(job.src), str(exc), exc.exit_status)]
        finally:
            for part in job.parts:
                part.unlink(missing_ok=True)
        if bad:
            results.append(bad[0])
    return results


def execute(jobs: list[LogJob], where: Where, work: Callable, *, overwrite: bool, progress: bool) -> int:
    """Run every job where `where` says; print each output written (in the order of the inputs);
    raise a UserError with the worst exit status if any log failed."""
    with connect(where, n_tasks=n_tasks(jobs), what=COMMAND) as pool:
        results = run_jobs(pool, jobs, work, overwrite=overwrite, progress=progress)
    failed = [(job.src, r) for job, r in zip(jobs, results) if isinstance(r, Failed)]
    for job, counts in zip(jobs, results):
        if not isinstance(counts, Failed):
            spans = f" (in {len(job.spans)} spans)" if job.spans else ""
            print(f"{job.dst}: " + ", ".join(f"{m}: {n} estimates" for m, n in counts.items()) + spans)
    if not failed:
        return 0
    if len(jobs) == 1:
        error = UserError(named(failed[0][1], failed[0][0]))
    else:
        error = UserError(f"{len(failed)} of {len(jobs)} logs failed ({', '.join(str(s) for s, _ in failed)}: "
                          "errors above); the outputs of the others are written")
    error.exit_status = max(f.exit_status for _, f in failed)
    raise error
