"""What the raw-file cameras share: raw file names, atomic transfer, and the camera base.

:class:`RawCamera` is the base of :class:`~drivers.cameras.raw_folder.RawFolderCamera` (a
folder written by tethering software) and :class:`~drivers.cameras.gphoto2.GPhoto2Camera`
(the ``gphoto2`` tool): both deliver one raw file per capture and hold nothing open
between calls. Nothing here decodes a raw file: that belongs to ``processing`` (rawpy).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Mapping

from ..errors import ClosesSafely
from ..roles import DetectorTiming

#: Seconds a raw capture costs beyond its exposure (the camera writing the file, its
#: download or transfer): the planner's estimate.
READOUT_S = 1.5

RAW_EXTENSIONS = frozenset({
    ".dng", ".cr2", ".cr3", ".crw", ".nef", ".nrw", ".arw", ".srf", ".sr2", ".raf", ".orf",
    ".rw2", ".pef", ".srw", ".3fr", ".iiq", ".erf", ".kdc", ".dcr", ".mos", ".mrw", ".x3f", ".rwl",
})
"""Raw file suffixes recognised (lower case; matching ignores case)."""


def is_raw_file(path: str | os.PathLike[str]) -> bool:
    """True for a visible file name with a raw suffix (hidden names are partial writes)."""
    p = Path(path)
    return not p.name.startswith(".") and p.suffix.lower() in RAW_EXTENSIONS


def transfer_atomically(src: Path, dest_dir: Path, name: str, *, move: bool) -> Path:
    """Copy or move ``src`` into ``dest_dir`` so that the final name only ever holds a whole file.

    The data go to a hidden temporary name in ``dest_dir``, are fsynced, then renamed;
    the directory is fsynced so the rename survives a crash. An existing file is never
    overwritten: ``name`` gets a ``_1``, ``_2``… suffix instead.

    Returns
    -------
    Path
        The final path.
    """
    dest_dir.mkdir(parents=True, exist_ok=True)
    stem, suffix = Path(name).stem, Path(name).suffix
    final, n = dest_dir / name, 0
    while final.exists():
        n += 1
        final = dest_dir / f"{stem}_{n}{suffix}"
    tmp = dest_dir / f".{final.name}.{os.getpid()}.partial"
    moved = False
    if move:
        try:
            os.rename(src, tmp)  # same filesystem: no copy needed
            moved = True
        except OSError:
            pass  # another filesystem (EXDEV): copy, then delete the source
    if not moved:
        with open(src, "rb") as fin, open(tmp, "xb") as fout:
            shutil.copyfileobj(fin, fout, 1 << 20)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, final)
    _fsync_dir(dest_dir)
    if move and not moved:
        os.unlink(src)
    return final


def _fsync_dir(path: Path) -> None:
    if os.name != "posix":
        return  # directories cannot be opened for fsync on Windows
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)



class RawCamera(ClosesSafely):
    """A camera that delivers one raw file per capture and holds nothing open between calls."""

    name: str
    device: str

    @staticmethod
    def timing(options: Mapping[str, Any]) -> DetectorTiming:
        """A raw camera's timing (either ``mode`` of the rig's ``raw-tether`` detector); opens nothing."""
        return DetectorTiming(readout_s=READOUT_S, camera=True)

    def close(self) -> None:
        """Nothing is held open between calls; present for the Camera role."""

    def _check_frames(self, frames: int) -> None:
        if frames != 1:
            raise ValueError(f"{self.device}: a raw capture is one file; frames must be 1, got {frames}")
