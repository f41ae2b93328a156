"""One runner per campaign folder: ``DIR/.gonio-run.lock``, held by the process running into DIR.

Two runs into one folder would both append to its journal (the second's rows collide with
the first's: ``UNIQUE constraint failed: samples.seq``). Every run — stop-and-go, adaptive,
fly, adaptive fly, real or ``--simulate`` — holds the folder's lock from before it reads or
writes anything in it until it ends (:func:`holding_folder` on each run function); a second
run is refused with one line naming the holder (PID, command line, since when) and exit 1,
having written nothing and sent nothing.

The lock is the ports' kind (:mod:`drivers.ownership`: ``flock``, gone with its process
however it ends). The file is removed when the run lets go, so it is there only while a run
holds the folder — or after a run was killed, still naming it: ``gonio status DIR`` says
"running" only for a live holder (:func:`running`), and "interrupted" after a kill
(:func:`interrupted_by`).
"""

from __future__ import annotations

import functools
import inspect
from contextlib import contextmanager
from pathlib import Path

from drivers.ownership import Holder, hold, holder, left_behind
from processing.files import making_folder

#: The lock file, in the campaign folder.
LOCK_NAME = ".gonio-run.lock"


def lock_path(folder: str | Path) -> Path:
    """The lock file of ``folder`` (resolved: two spellings of one folder are one lock)."""
    return Path(folder).resolve() / LOCK_NAME


@contextmanager
def hold_folder(folder: str | Path):
    """Hold ``folder``'s lock for the ``with`` block (re-entrant within a process), making
    the folder if needed. Folders made here for a run that then wrote nothing are removed
    again: a refused run leaves nothing behind.

    Raises
    ------
    drivers.ownership.Busy
        Another process runs into ``folder`` (a DeviceError: exit 1).
    """
    folder = Path(folder)
    with making_folder(folder), hold(lock_path(folder), f"campaign folder {folder}",
                                     nothing="nothing was written or sent"):
        yield


def holding_folder(run):
    """Decorate a run function whose ``folder`` argument names its campaign folder: the
    folder's lock is held around the whole call (:func:`hold_folder`)."""
    signature = inspect.signature(run)

    @functools.wraps(run)
    def wrapper(*args, **kwargs):
        folder = signature.bind_partial(*args, **kwargs).arguments["folder"]
        with hold_folder(folder):
            return run(*args, **kwargs)

    return wrapper


def running(folder: str | Path) -> Holder | None:
    """The live process that runs into ``folder`` now, or None."""
    return holder(lock_path(folder))


def interrupted_by(folder: str | Path) -> Holder | None:
    """The run that held ``folder`` and ended without letting go (killed, crashed, a power
    cut), as its lock file recorded it; None when no run is running or was cut short."""
    return left_behind(lock_path(folder))
