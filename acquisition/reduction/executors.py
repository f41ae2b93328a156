"""Where per-capture work runs: this process, the local cores, or a Dask cluster.

All three are ``concurrent.futures``-style executors, so the processing code has one path:
``executor.map(fn, items)``. ``--scheduler ADDRESS`` connects to a Dask distributed
scheduler (``dask.distributed.Client(ADDRESS).get_executor()``); the default uses the local
cores with processes once there is enough work to pay for them.
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from typing import TYPE_CHECKING, Iterator

if TYPE_CHECKING:
    from dask.distributed import Client

log = logging.getLogger(__name__)

#: Below this many items the work runs in this process (starting workers costs ~0.3 s).
MIN_ITEMS_FOR_WORKERS = 16


class InlineExecutor(Executor):
    """Runs each call at once, in this process (small jobs, debugging)."""

    def submit(self, fn, /, *args, **kwargs):
        from concurrent.futures import Future

        f = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            f.set_exception(exc)
        return f


@contextmanager
def executor_for(n_items: int, scheduler: str | Client | None = None, workers: int | None = None) -> Iterator[Executor]:
    """An executor for ``n_items`` independent tasks.

    Parameters
    ----------
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``), or an existing
        ``dask.distributed.Client`` object.
    workers : int, optional
        Local worker processes (default: the number of cores).
    """
    if scheduler is not None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs Dask: pip install 'gonio[cluster]'") from None
        client = scheduler if isinstance(scheduler, Client) else None
        if client is None:
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
        log.info("running %d tasks on the Dask cluster at %s", n_items, client.scheduler.address)
        try:
            yield client.get_executor()
        finally:
            if client is not scheduler:
                client.close()
        return
    workers = workers or os.cpu_count() or 1
    if n_items < MIN_ITEMS_FOR_WORKERS or workers < 2:
        yield InlineExecutor()
        return
    with ProcessPoolExecutor(max_workers=min(workers, n_items)) as pool:
        yield pool
