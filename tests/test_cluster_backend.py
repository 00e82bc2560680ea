"""Where tasks run, without a cluster: every task's outcome in task order, a task's error as its
outcome (a user error's message and status, another error's type and place), the options' user
errors, and the commands without Dask installed (-j 1 runs, -j N says how to install it)."""
from __future__ import annotations

import sys

import pytest

import cluster.backend as backend
from cluster import INSTALL_HINT, Done, Failed, Pool, Task, TasksFailed, Where, run_tasks, values
from daq.cli import main
from rigcore.errors import LogFormatError, UserError
from test_cli_sim import SCENES


def _square(x: int) -> int:
    if x == 2:
        raise LogFormatError("two.h5: corrupt")
    if x == 3:
        raise ZeroDivisionError("no")
    return x * x


def test_each_task_has_its_outcome_in_order_and_one_error_costs_only_its_task():
    tasks = [Task(f"t{x}", _square, (x,)) for x in range(5)]
    seen = []
    out = run_tasks(Pool(), tasks, progress=False, on_result=lambda i, o: seen.append((i, type(o))))
    assert [type(o) for o in out] == [Done, Done, Failed, Failed, Done]
    assert [o.value for o in out if isinstance(o, Done)] == [0, 1, 16]
    assert out[2] == Failed("t2", "two.h5: corrupt", 2)
    assert out[3].exit_status == 1 and out[3].message.startswith("ZeroDivisionError: no (at ")
    assert __file__ in out[3].message
    assert seen == [(i, type(o)) for i, o in enumerate(out)]
    with pytest.raises(TasksFailed) as e:
        values(out)
    assert e.value.exit_status == 2
    assert "2 of 5 tasks failed: t2: two.h5: corrupt; t3: ZeroDivisionError" in str(e.value)
    assert values(out[:2]) == [0, 1]


@pytest.mark.parametrize("kwargs, words", [({"jobs": 0}, "-j must be at least 1"),
                                           ({"jobs": 2, "scheduler": "tcp://127.0.0.1:8786"}, "exclude")])
def test_options_that_contradict_are_user_errors(kwargs, words):
    with pytest.raises(UserError, match=words):
        Where(**kwargs)


@pytest.fixture(scope="module")
def two_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    out = []
    for seed in (1, 2):
        p = d / f"run{seed}.h5"
        assert main(["sim", str(SCENES / "paper-table1.toml"), "-o", str(p), "--duration", "1", "--seed", str(seed),
                     "--quiet"]) == 0
        out.append(str(p))
    return out


def test_a_scheduler_that_is_not_there_is_one_line(two_logs, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(backend, "CONNECT_TIMEOUT_S", 2.0)
    for address, words in ((str(tmp_path / "no-such-file.json"), "neither a scheduler file nor an address"),
                           ("tcp://127.0.0.1:1", "cannot reach the scheduler")):
        assert main(["reprocess", *two_logs, "--scheduler", address, "-o", str(tmp_path), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("rig reprocess: error: --scheduler ") and words in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_without_dask_one_process_works_and_more_say_how_to_install_it(two_logs, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed: ImportError
    assert main(["reprocess", *two_logs, "-j", "2", "-o", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"rig reprocess: error: rig reprocess -j 2 runs on Dask distributed, which is not installed: "
                   f"{INSTALL_HINT}"]
    assert list(tmp_path.iterdir()) == []
    assert main(["bench", "--quick", "--scheduler", "tcp://127.0.0.1:8786", "-o", str(tmp_path / "b")]) == 2
    assert INSTALL_HINT in capsys.readouterr().err
    assert main(["reprocess", *two_logs, "-o", str(tmp_path), "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b", "run1.est.h5", "run2.est.h5"]
