"""Writing files so that they are either absent or complete — whatever happens mid-write.

Everything above the drivers writes through here (journal captures, products, textures,
MERL files, DNGs, calibration files): a temporary file in the same folder (hidden, so folder
watchers ignore it), fsync, rename over the target, fsync the folder (so the rename itself
survives a power cut).
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def fsync_dir(folder: str | os.PathLike[str]) -> None:
    """Make a rename in ``folder`` durable (no-op where folders cannot be opened, e.g. Windows)."""
    if os.name != "posix":
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path`` durably.

    Whatever the body writes to the temporary path becomes ``path`` only if the body
    returns; on an exception the temporary file is removed and ``path`` is untouched.
    ``suffix`` lets writers that choose their format by extension (e.g. OpenEXR) work.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; these are ordinary data files
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def write_bytes_atomically(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


@contextmanager
def making_folder(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Make ``folder`` (and its missing parents) for the ``with`` block; those made here that
    are still empty at its end are removed again, innermost first: a block that wrote nothing
    (a refused or failed run) leaves no folders behind."""
    folder = Path(folder)
    made = []
    at = folder.absolute()
    while not at.exists():
        made.append(at)
        at = at.parent
    folder.mkdir(parents=True, exist_ok=True)
    try:
        yield folder
    finally:
        for path in made:
            try:
                path.rmdir()
            except OSError:  # not empty: the block wrote into it
                break
