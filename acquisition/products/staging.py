"""Products built beside their folder and swapped in whole, so that a ``gonio process`` killed
at any moment leaves the previous products as they were (or none), never a mix of two runs.

:func:`process_folder <acquisition.products.process.process_folder>` writes every product into a
fresh staging folder in the destination's parent (same filesystem, so a rename is atomic)::

    with holding_products(dest):
        recover(dest)                     # what a killed run left: put back or removed
        with staged_products(dest) as stage:
            ...                           # every product written into ``stage``
        # here ``stage`` has become ``dest`` in one step; the old products are deleted

The swap is one ``renameat2(RENAME_EXCHANGE)`` on Linux (the old and the new folder trade
names atomically). Where that is missing (not glibc >= 2.28, not Linux) or the filesystem
refuses it (EINVAL, ENOSYS, EOPNOTSUPP) it is two renames: old -> ``.NAME-old-*``, staging ->
``NAME``; a kill between them leaves ``NAME`` missing and the old folder whole under its
``-old-`` name, and :func:`recover` puts it back. The names, all in ``dest``'s parent:

- ``.NAME-staging-<pid>-<random>``: being built (or, after an exchange, the old products on
  their way out);
- ``.NAME-old-<pid>-<random>``: the old products between the fallback's two renames;
- ``.NAME.lock``: held (:func:`drivers.ownership.hold`, ``flock``) by the process updating
  ``NAME``, from before it looks at leftovers until its swap is done; so whatever of the above
  a holder finds was left by a run that is gone, and two runs never swap at once (the second
  is refused, naming the first).

``dest`` is owned by ``gonio process``: it is replaced whole, files it did not write
included. :func:`check_replaceable` refuses an ``--out`` that holds something else.
"""

from __future__ import annotations

import errno
import logging
import os
import secrets
import shutil
import stat
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from drivers.ownership import hold
from processing.files import fsync_dir, making_folder

log = logging.getLogger(__name__)

#: renameat2's flag: swap the two names (linux/fs.h).
RENAME_EXCHANGE = 2
_AT_FDCWD = -100
#: Errors meaning "this kernel or filesystem cannot exchange": take the two-rename fallback.
_CANNOT_EXCHANGE = {errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP}


def staging_prefix(dest: Path) -> str:
    return f".{dest.name}-staging-"


def old_prefix(dest: Path) -> str:
    return f".{dest.name}-old-"


def lock_file(dest: Path) -> Path:
    """The lock file of ``dest`` (resolved: two spellings of one folder are one lock)."""
    dest = Path(dest).resolve()
    return dest.parent / f".{dest.name}.lock"


def leftovers(dest: str | Path) -> list[Path]:
    """The staging and old folders of ``dest`` in its parent (a killed run's, or a live one's)."""
    dest = Path(dest)
    try:
        names = os.listdir(dest.parent)
    except FileNotFoundError:
        return []
    return sorted(dest.parent / n for n in names if n.startswith((staging_prefix(dest), old_prefix(dest))))


@contextmanager
def holding_products(dest: str | Path) -> Iterator[None]:
    """Hold ``dest``'s lock for the ``with`` block, its parent made if need be (and removed
    again if it is still empty at the end: a run that fails leaves no folders behind).

    Raises
    ------
    drivers.ownership.Busy
        Another process is updating ``dest`` (a DeviceError: one line naming it).
    """
    dest = Path(dest)
    with making_folder(dest.parent), hold(lock_file(dest), f"products folder {dest}", nothing="nothing was written"):
        yield


def check_replaceable(dest: str | Path, flag: str | None = None) -> None:
    """Refuse a ``dest`` that is not gonio's to replace: a file; and, when it was given by
    ``flag`` (``--out``) rather than being ``DIR/products``, a non-empty folder without
    ``manifest.json`` (someone's other folder: swapping it away would delete their files)."""
    dest = Path(dest)
    name = f"{flag} {dest}" if flag else str(dest)
    if not dest.exists():
        return
    if not dest.is_dir():
        raise ValueError(f"{name}: is a file, not a folder for the products")
    if flag and any(dest.iterdir()) and not (dest / "manifest.json").is_file():
        raise ValueError(f"{name}: the folder holds other files and no manifest.json (no products of gonio "
                         "process), and the products replace it whole; give a new or empty folder")


def recover(dest: str | Path) -> None:
    """Undo what killed runs left beside ``dest`` (call while holding its lock): a missing
    ``dest`` with an ``-old-`` folder gets it back (a kill between the fallback's renames);
    every other staging or old folder is removed."""
    dest = Path(dest)
    found = leftovers(dest)
    olds = [p for p in found if p.name.startswith(old_prefix(dest))]
    if not dest.exists() and olds:
        back = max(olds, key=_manifest_time)  # one in practice; several only if someone removed dest by hand
        os.rename(back, dest)
        fsync_dir(dest.parent)
        log.warning("%s: put back the previous products from %s (a run was killed while swapping them)",
                    dest, back.name)
        found.remove(back)
    for path in found:
        log.warning("%s: removing %s, left by a killed run", dest, path.name)
        _remove(path)


@contextmanager
def staged_products(dest: str | Path) -> Iterator[Path]:
    """Yield a fresh, empty staging folder beside ``dest`` (call while holding its lock); when
    the block returns, the staging folder becomes ``dest`` in one step and the old ``dest`` is
    deleted. When the block raises, the staging folder is removed and ``dest`` is untouched."""
    dest = Path(dest)
    if not os.access(dest.parent, os.W_OK):
        raise ValueError(f"{dest.parent}: read-only; the products are built beside {dest.name} there and swapped "
                         "into place, so the folder must be writable (give --out elsewhere)")
    stage = _make(dest.parent, staging_prefix(dest))
    try:
        yield stage
        swap_into_place(stage, dest)
    except BaseException:
        _remove(stage)  # after an exchange it holds the old products: removing them is what was left to do
        raise


def swap_into_place(stage: Path, dest: Path) -> None:
    """Make ``stage`` (a folder beside ``dest``) be ``dest`` in one step, and delete the old one."""
    if not dest.exists():
        os.rename(stage, dest)  # nothing to replace: a plain rename
        fsync_dir(dest.parent)
        return
    os.chmod(stage, stat.S_IMODE(dest.stat().st_mode))  # keep the folder's permissions (a shared folder's g+w)
    if exchange(stage, dest):
        fsync_dir(dest.parent)
        _remove(stage)  # now the old products
        return
    old = _make(dest.parent, old_prefix(dest), make=False)
    os.rename(dest, old)
    try:
        os.rename(stage, dest)
    except BaseException:
        os.rename(old, dest)  # back as it was
        raise
    fsync_dir(dest.parent)
    _remove(old)


def exchange(a: Path, b: Path) -> bool:
    """Swap the names ``a`` and ``b`` atomically (``renameat2(RENAME_EXCHANGE)``); False when
    this system or filesystem cannot (then nothing happened), OSError for any other failure."""
    fn = _renameat2()
    if fn is None:
        return False
    import ctypes

    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in _CANNOT_EXCHANGE:
        log.info("renameat2(RENAME_EXCHANGE) refused (%s): swapping the products by two renames",
                 os.strerror(code))
        return False
    raise OSError(code, f"cannot exchange {a} and {b}: {os.strerror(code)}")


def _renameat2():
    """libc's renameat2 (glibc >= 2.28, Linux), or None."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # no such symbol: an older glibc, musl
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def _make(parent: Path, prefix: str, *, make: bool = True) -> Path:
    """A new name ``parent/prefix<pid>-<random>`` (the folder made with the umask's mode,
    unlike mkdtemp's 0700), or only the name."""
    while True:
        path = parent / f"{prefix}{os.getpid()}-{secrets.token_hex(4)}"
        if not make:
            if not os.path.lexists(path):
                return path
            continue
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue


def _remove(path: Path) -> None:
    """Delete a staging or old folder; a failure to delete only leaves it for the next run."""
    try:
        shutil.rmtree(path)
    except FileNotFoundError:
        pass
    except OSError as exc:
        log.warning("%s: could not remove it (%s); the next gonio process will try again", path, exc)


def _manifest_time(path: Path) -> float:
    try:
        return (path / "manifest.json").stat().st_mtime
    except OSError:
        return float("-inf")


def products_folder(folder: Path, out: str | Path | None = None) -> Path:
    """Where the products of ``folder`` go: ``out``, else ``DIR/products``; refused in one line
    when they cannot be written there (a read-only, archived or shared folder: give ``--out``),
    before anything is computed. The campaign folder itself is only read."""
    products = Path(out) if out is not None else Path(folder) / "products"
    existing = products
    while not existing.exists() and existing.parent != existing:
        existing = existing.parent  # the products folder will be made in there
    if not os.access(existing, os.W_OK):
        if out is None:
            raise ValueError(f"{folder}: the folder is read-only (products cannot be written to {products}); give "
                             "--out OUT to write them elsewhere")
        raise ValueError(f"--out {out}: cannot write the products there ({existing} is read-only)")
    return products
