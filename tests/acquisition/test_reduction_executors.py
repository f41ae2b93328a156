"""acquisition.reduction.executors: small jobs run in this process, larger ones on worker
processes, a Dask client is used (and left open when it was the caller's); every executor gives
the same results in the same order, and a failure comes back as the call's exception."""

from __future__ import annotations

import os
import sys
from concurrent.futures import ProcessPoolExecutor

import pytest

from acquisition.reduction.executors import MIN_ITEMS_FOR_WORKERS, InlineExecutor, executor_for


def square_and_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def refuse(x: int) -> int:
    raise ValueError(f"item {x} is bad")


def test_the_inline_executor_runs_at_once_in_this_process():
    ex = InlineExecutor()
    f = ex.submit(square_and_pid, 3)
    assert f.done() and f.result() == (9, os.getpid())
    bad = ex.submit(refuse, 4)
    assert bad.done() and isinstance(bad.exception(), ValueError)
    with pytest.raises(ValueError, match="item 4 is bad"):
        bad.result()
    assert list(ex.map(square_and_pid, range(3))) == [(0, os.getpid()), (1, os.getpid()), (4, os.getpid())]


@pytest.mark.parametrize("n, workers", [(MIN_ITEMS_FOR_WORKERS - 1, 4), (MIN_ITEMS_FOR_WORKERS * 4, 1), (0, None)])
def test_few_items_or_one_worker_run_in_this_process(n, workers):
    with executor_for(n, workers=workers) as ex:
        assert isinstance(ex, InlineExecutor)
        assert [r for r, _ in ex.map(square_and_pid, range(n))] == [x * x for x in range(n)]


def test_enough_items_run_on_worker_processes_in_order():
    n = MIN_ITEMS_FOR_WORKERS
    with executor_for(n, workers=2) as ex:
        assert isinstance(ex, ProcessPoolExecutor)
        got = list(ex.map(square_and_pid, range(n)))
        with pytest.raises(ValueError, match="item 0 is bad"):
            list(ex.map(refuse, range(n)))
    assert [r for r, _ in got] == [x * x for x in range(n)]
    assert os.getpid() not in {pid for _, pid in got}


def test_a_dask_client_given_is_used_and_left_open():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        with executor_for(3, scheduler=client) as ex:
            assert [r for r, _ in ex.map(square_and_pid, range(3))] == [0, 1, 4]
        assert client.status == "running"  # the caller's to close
        with executor_for(3, scheduler=client.scheduler.address) as ex:  # an address: a client of its own
            assert [r for r, _ in ex.map(square_and_pid, range(3))] == [0, 1, 4]
        assert client.status == "running"


def test_a_scheduler_without_dask_is_one_line_naming_the_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if Dask were not installed
    with pytest.raises(ValueError, match=r"^--scheduler needs Dask: pip install 'gonio\[cluster\]'$"):
        with executor_for(3, scheduler="tcp://127.0.0.1:8786"):
            pass
