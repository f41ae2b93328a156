"""The MERL BRDF database format (``.binary``; Matusik, Pfister, Brand & McMillan 2003).

Layout (little-endian, as the files are distributed and as MERL's ``BRDFRead.cpp`` reads
them on x86):

- three int32: the table dimensions (90, 90, 180) = (θh, θd, φd) bins;
- three planes R, G, B of 90·90·180 = 1,458,000 float64 each, in that order:
  34,992,012 bytes in all.

Bin of a direction pair, in Rusinkiewicz's half/difference angles
(:func:`processing.geometry.half_diff_angles`), exactly as ``BRDFRead.cpp``:

- θh_idx = int(√(θh/(π/2) · 90 · 90)) — non-linear, so that the bins crowd towards θh = 0
  where specular peaks are; 0 for θh <= 0;
- θd_idx = int(θd/(π/2) · 90);
- φd is folded by reciprocity: φd < 0 → φd + π, then φd_idx = int(φd/π · 180);
- every index clamped to its range; flat index = φd_idx + 180·θd_idx + 180·90·θh_idx.

Stored values are f_r divided by a per-channel scale: f_r = stored · (1/1500, 1.15/1500,
1.66/1500) for R, G, B. Negative values (−1 in the database) mark bins without a
measurement — in the distributed files and, here, bins whose centre configuration lies
below the horizon.

Bin centres (for :func:`tabulate`): θh = ((i + ½)/90)² · π/2, θd = (j + ½)/90 · π/2,
φd = (k + ½)/180 · π, with φh = 0 (the table is isotropic), turned into directions with
:func:`processing.geometry.half_diff_to_directions`.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .files import atomic_path
from .geometry import half_diff_angles, half_diff_to_directions
from .isotropic import IsotropicTable
from .models import BRDF

log = logging.getLogger(__name__)

__all__ = ["MERLBRDF", "MERLFormatError", "read_merl", "write_merl", "tabulate", "merl_index",
           "MERL_SHAPE", "MERL_SCALE", "MERL_FILE_SIZE"]

#: Bins in θh, θd, φd.
MERL_SHAPE = (90, 90, 180)
_N_BINS = MERL_SHAPE[0] * MERL_SHAPE[1] * MERL_SHAPE[2]
#: f_r = stored value × scale, per channel R, G, B (BRDFRead.cpp's RED/GREEN/BLUE_SCALE).
MERL_SCALE = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
#: 3 int32 dims + 3 planes of float64.
MERL_FILE_SIZE = 3 * 4 + 3 * _N_BINS * 8
_HEADER = np.dtype("<i4")
_DATA = np.dtype("<f8")
#: Bins tabulated per batch (bounds the memory of the model's temporaries to ~100 MB).
_BATCH = 200_000

INVALID_MODES = ("nan", "zero")


class MERLFormatError(ValueError):
    """A file that is not a MERL ``.binary`` table; the message names the file."""


def merl_index(wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
    """Flat MERL bin index (...,) of direction pairs (..., 3) (module notes).

    Directions must be unit vectors on the upper hemisphere; nothing is checked here
    (:class:`MERLBRDF` does the checks).
    """
    theta_h, _, theta_d, phi_d = half_diff_angles(wi, wo)
    nh, nd, npd = MERL_SHAPE
    # the order of operations follows BRDFRead.cpp, so that bin edges round the same way
    ih = np.floor(np.sqrt(np.maximum(theta_h, 0.0) / (np.pi / 2) * nh * nh))
    ih = np.where(theta_h <= 0, 0, np.clip(ih, 0, nh - 1))
    idd = np.clip(np.floor(theta_d / (np.pi / 2) * nd), 0, nd - 1)
    phi_d = np.where(phi_d < 0, phi_d + np.pi, phi_d)
    ipd = np.clip(np.floor(phi_d / np.pi * (2 * npd) / 2.0), 0, npd - 1)
    return (ipd + npd * idd + npd * nd * ih).astype(np.int64)


def bin_centre_directions() -> tuple[np.ndarray, np.ndarray]:
    """(ωi, ωo) at every bin centre, shape MERL_SHAPE + (3,) each (module notes)."""
    nh, nd, npd = MERL_SHAPE
    theta_h = ((np.arange(nh) + 0.5) / nh) ** 2 * (np.pi / 2)
    theta_d = (np.arange(nd) + 0.5) / nd * (np.pi / 2)
    phi_d = (np.arange(npd) + 0.5) / npd * np.pi
    th, td, pd = np.meshgrid(theta_h, theta_d, phi_d, indexing="ij")
    return half_diff_to_directions(th, 0.0, td, pd)


def tabulate(model: BRDF, *, nan_as_missing: bool = False) -> np.ndarray:
    """f_r of ``model`` at the MERL bin centres: (3, 90, 90, 180) [1/sr], −1 where invalid.

    A bin is invalid when its centre has ωi or ωo at or below the horizon. A grey model
    (no channel axis) fills all three channels; a model must otherwise have 3 channels.
    With ``nan_as_missing`` (measured tables, e.g. :class:`processing.isotropic.IsotropicTable`,
    whose eval is NaN where there is no data) a NaN in any channel marks the bin invalid
    (−1 in all three); otherwise, and for ±inf always, non-finite values raise ValueError.
    """
    channels = getattr(model, "channels", None)
    if channels not in (None, 3):
        raise ValueError(f"merl: a MERL table holds 3 channels (R, G, B); the model {model!r} has {channels}")
    wi, wo = bin_centre_directions()
    wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    out = np.full((_N_BINS, 3), -1.0)
    for start in range(0, _N_BINS, _BATCH):
        sl = slice(start, start + _BATCH)
        v = valid[sl]
        f = np.asarray(model.eval(wi[sl][v], wo[sl][v]), dtype=float)
        out[sl][v] = f if f.ndim == 2 else f[:, None]
    if nan_as_missing:
        out[np.isnan(out).any(axis=1)] = -1.0
    if not np.all(np.isfinite(out)):
        raise ValueError(f"merl: the model {model!r} gave {int((~np.isfinite(out)).sum())} non-finite value(s) "
                         "at bin centres")
    return np.ascontiguousarray(out.T).reshape((3,) + MERL_SHAPE)


class MERLBRDF(BRDF):
    """A measured isotropic BRDF in the MERL table layout, usable wherever a model is.

    ``eval(wi, wo)`` returns (..., 3) f_r [1/sr] (R, G, B) by **nearest-bin lookup**: the value
    of the bin the configuration falls into (MERL's own ``lookup_brdf_val``; no interpolation,
    so the error is the table's variation across one bin). The base class's conventions
    hold: 0 at or below the horizon, NaN for NaN directions, input checks.

    Parameters
    ----------
    table : array (3, 90, 90, 180)
        f_r [1/sr] per channel (already multiplied by :data:`MERL_SCALE`); negative values
        mark invalid bins.
    invalid : {"nan", "zero"}
        What an invalid bin evaluates to: NaN (default: no data is not zero reflectance,
        and a fit refuses NaN loudly) or 0 (for rendering, e.g. as a simulated sample).
    name : str
        A label for ``repr`` (the file name when read).
    """

    albedo_space = "half"  # tabulated in half-vector angles, lobes are round about n there
    #: Measured data promise nothing about ∫ f cos θo dωo.
    energy_conserving = False

    def __init__(self, table: npt.ArrayLike, invalid: str = "nan", name: str = "") -> None:
        table = np.asarray(table, dtype=float)
        if table.shape != (3,) + MERL_SHAPE:
            raise ValueError(f"MERLBRDF: table must have shape {(3,) + MERL_SHAPE}, got {table.shape}")
        if invalid not in INVALID_MODES:
            raise ValueError(f"MERLBRDF: invalid must be one of {', '.join(INVALID_MODES)}; got {invalid!r}")
        if not np.all(np.isfinite(table)):
            raise ValueError(f"MERLBRDF: table has {int((~np.isfinite(table)).sum())} non-finite value(s); "
                             "mark missing bins with −1")
        self.table = table
        self.invalid = invalid
        self.name = name
        self.channels = 3
        self._params = {}
        flat = table.reshape(3, -1).T  # (bins, 3): one gather per lookup
        bad = flat < 0
        self._lookup = np.where(bad, np.nan if invalid == "nan" else 0.0, flat)
        self.valid_fraction = float(1.0 - bad.any(axis=1).mean())

    def __repr__(self) -> str:
        return f"MERLBRDF(name={self.name!r}, invalid={self.invalid!r}, valid bins {self.valid_fraction:.1%})"

    def _eval(self, wi: np.ndarray, wo: np.ndarray, cos_i: np.ndarray, cos_o: np.ndarray,
              above: np.ndarray) -> np.ndarray:
        # below the horizon the base class writes 0; look those up as the pole to stay in range
        pole = np.array([0.0, 0.0, 1.0])
        wi = np.where(above[..., None], wi, pole)
        wo = np.where(above[..., None], wo, pole)
        return self._lookup[merl_index(wi, wo)]


def read_merl(path: str | os.PathLike[str], invalid: str = "nan") -> MERLBRDF:
    """Read a MERL ``.binary`` file (module notes) into a :class:`MERLBRDF`.

    Raises
    ------
    FileNotFoundError
        No such file.
    MERLFormatError
        Wrong size, wrong dimensions, or non-finite values; the message names the file and
        what was expected.
    """
    path = Path(path)
    size = path.stat().st_size
    if size != MERL_FILE_SIZE:
        raise MERLFormatError(
            f"{path}: not a MERL .binary BRDF: expected {MERL_FILE_SIZE} bytes (3 int32 dims {MERL_SHAPE} "
            f"+ 3 × {_N_BINS} float64), the file has {size}"
        )
    with open(path, "rb") as fh:
        dims = np.frombuffer(fh.read(3 * _HEADER.itemsize), dtype=_HEADER)
        if tuple(int(d) for d in dims) != MERL_SHAPE:
            raise MERLFormatError(f"{path}: not a MERL .binary BRDF: expected dims {MERL_SHAPE}, "
                                  f"the header says {tuple(dims.tolist())}")
        data = np.frombuffer(fh.read(), dtype=_DATA)
    if data.size != 3 * _N_BINS:  # the file changed between stat and read
        raise MERLFormatError(f"{path}: expected {3 * _N_BINS} float64 values after the header, read {data.size}")
    if not np.all(np.isfinite(data)):
        raise MERLFormatError(f"{path}: {int((~np.isfinite(data)).sum())} non-finite value(s) in the table "
                              "(corrupt file?)")
    stored = data.reshape((3,) + MERL_SHAPE)
    # −1 marks invalid bins; scaling would turn it into −1/1500, still negative, still invalid
    table = stored * MERL_SCALE[:, None, None, None]
    brdf = MERLBRDF(table, invalid=invalid, name=path.name)
    log.debug("merl: read %s (%.1f%% valid bins)", path, 100 * brdf.valid_fraction)
    return brdf


def write_merl(path: str | os.PathLike[str], brdf_or_table: Any, *, overwrite: bool = False) -> Path:
    """Write a MERL ``.binary`` file atomically (temporary file, fsync, rename, fsync folder).

    Parameters
    ----------
    path : path-like
        Destination; its folder must exist.
    brdf_or_table : BRDF, IsotropicTable or array (3, 90, 90, 180)
        A :class:`MERLBRDF` (its table is written as is), a measured
        :class:`processing.isotropic.IsotropicTable` of any resolution (resampled to MERL's
        bins by evaluating it at MERL's bin centres, in its own interpolation mode; bins
        where it has no data — NaN — are written as the no-measurement marker −1; a
        single-channel table fills R, G and B, a 3-channel one its own), any other model
        (tabulated at the bin centres with :func:`tabulate`), or a table of f_r [1/sr] with
        negative values for invalid bins.
    overwrite : bool
        Replace an existing file; otherwise an existing ``path`` raises FileExistsError.

    Returns
    -------
    Path
        The file written (exactly :data:`MERL_FILE_SIZE` bytes).
    """
    path = Path(path)
    if isinstance(brdf_or_table, MERLBRDF):
        table = brdf_or_table.table
    elif isinstance(brdf_or_table, IsotropicTable):
        table = tabulate(brdf_or_table, nan_as_missing=True)
    elif isinstance(brdf_or_table, BRDF) or hasattr(brdf_or_table, "eval"):
        table = tabulate(brdf_or_table)
    else:
        table = np.asarray(brdf_or_table, dtype=float)
        if table.shape != (3,) + MERL_SHAPE:
            raise ValueError(f"write_merl {path}: a table must have shape {(3,) + MERL_SHAPE}, got {table.shape}")
        if not np.all(np.isfinite(table)):
            raise ValueError(f"write_merl {path}: the table has {int((~np.isfinite(table)).sum())} non-finite value(s)")
    if path.exists() and not overwrite:
        raise FileExistsError(f"write_merl: {path} exists (pass overwrite=True to replace it)")
    # invalid bins are stored as exactly −1, the database's marker, whatever negative value came in
    stored = np.where(table < 0, -1.0, table / MERL_SCALE[:, None, None, None])
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(np.asarray(MERL_SHAPE, dtype=_HEADER).tobytes())
        fh.write(np.ascontiguousarray(stored, dtype=_DATA).tobytes())
    log.debug("merl: wrote %s", path)
    return path
