"""Writing CFA raw frames as DNG files that LibRaw (rawpy) decodes.

The file is a single-IFD DNG (Adobe DNG Specification 1.4/1.7: the raw image may be IFD 0,
``NewSubFileType`` 0) written with ``tifffile``: 16-bit uncompressed CFA data with
PhotometricInterpretation 32803, the TIFF/EP CFA tags (CFARepeatPatternDim 33421,
CFAPattern 33422), the DNG tags LibRaw needs (DNGVersion, BlackLevelRepeatDim/BlackLevel,
WhiteLevel, UniqueCameraModel, ColorMatrix1, CalibrationIlluminant1, AsShotNeutral) and an
EXIF IFD with ExposureTime and ISOSpeedRatings. LibRaw reads ExposureTime from IFD 0 but
ISO only from an EXIF IFD, and tifffile cannot write IFD-typed tags, so the EXIF IFD is
appended after tifffile has finished and the ExifIFD pointer (34665, LONG) patched in.

Files are written atomically: to a hidden temporary name in the destination folder
(``RawFolderCamera`` ignores hidden names), fsynced, renamed, and the folder fsynced.
"""

from __future__ import annotations

import logging
import os
import struct
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np
import tifffile

from processing.files import atomic_path

log = logging.getLogger(__name__)

#: CFA colour codes of TIFF/EP and DNG: 0 red, 1 green, 2 blue.
CFA_CODES = {"R": 0, "G": 1, "B": 2}
CFA_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")

# TIFF field types
_BYTE, _ASCII, _SHORT, _LONG, _RATIONAL, _UNDEFINED, _SRATIONAL = 1, 2, 3, 4, 5, 7, 10
_EXIF_IFD = 34665
#: tifffile refuses to write tag 34665; this unregistered neighbour (same sort position
#: among our tags) is written instead and renamed in place once the EXIF IFD exists.
_EXIF_PLACEHOLDER = 34666
#: D65, EXIF LightSource code 21.
ILLUMINANT_D65 = 21
#: Denominator bound for rationals; 1e-7 relative is far below any exposure or matrix
#: precision that matters, and fits 32-bit numerators for values up to ~400.
_RATIONAL_DENOMINATOR = 10_000_000


def _rationals(values, signed: bool = False) -> list[int]:
    out: list[int] = []
    for v in np.ravel(np.asarray(values, dtype=float)):
        f = Fraction(float(v)).limit_denominator(_RATIONAL_DENOMINATOR)
        num, den = f.numerator, f.denominator
        lim = 2**31 - 1 if signed else 2**32 - 1
        while abs(num) > lim:  # large values: trade denominator digits for range
            num, den = round(num / 10), max(1, round(den / 10))
        out += [num, den]
    return out


def cfa_pattern_codes(pattern: str) -> tuple[int, int, int, int]:
    """The four CFAPattern codes of a 2×2 pattern name such as ``"RGGB"`` (row-major)."""
    p = pattern.upper()
    if p not in CFA_PATTERNS:
        raise ValueError(f"dng: CFA pattern must be one of {', '.join(CFA_PATTERNS)}, got {pattern!r}")
    return tuple(CFA_CODES[ch] for ch in p)  # type: ignore[return-value]


def write_dng(
    path: str | os.PathLike[str],
    raw: np.ndarray,
    *,
    cfa_pattern: str = "RGGB",
    black_level_dn: float | Sequence[float] | np.ndarray = 0,
    white_level_dn: int = 65535,
    exposure_s: float | None = None,
    iso: float | None = None,
    camera_model: str = "gonio simulated camera",
    color_matrix: np.ndarray | None = None,
    as_shot_neutral: Sequence[float] = (1.0, 1.0, 1.0),
    overwrite: bool = False,
) -> Path:
    """Write a CFA raw frame as a DNG, atomically.

    Parameters
    ----------
    path : path-like
        Destination file (``.dng``); its folder must exist.
    raw : array (H, W) uint16
        The CFA raw data in DN, as the sensor read it out (black level included).
        LibRaw rejects images smaller than 22 px on either side.
    cfa_pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}
        Colours of the top-left 2×2 block, row-major.
    black_level_dn : float or sequence of 4 floats
        One black level, or one per 2×2 pattern position (row-major, the DNG BlackLevel
        order with BlackLevelRepeatDim (2, 2)), DN.
    white_level_dn : int
        Saturation level, DN (WhiteLevel).
    exposure_s : float, optional
        Exposure time, s (EXIF ExposureTime, in IFD 0 and the EXIF IFD).
    iso : float, optional
        ISO speed (EXIF ISOSpeedRatings, rounded to an integer).
    camera_model : str
        UniqueCameraModel (also Make/Model).
    color_matrix : array (3, 3), optional
        ColorMatrix1, XYZ (D65) → camera; identity by default (camera RGB taken as XYZ:
        fine for raw radiometry, where no colour conversion is wanted).
    as_shot_neutral : sequence of 3 floats
        AsShotNeutral (camera RGB of a neutral); (1, 1, 1) = no white balance.
    overwrite : bool
        Replace an existing file; otherwise an existing ``path`` raises FileExistsError.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise ValueError(f"dng: raw must be a 2-D uint16 array, got {raw.dtype} with shape {raw.shape}")
    if raw.shape[0] % 2 or raw.shape[1] % 2:
        raise ValueError(f"dng: raw height and width must be even for a 2×2 CFA, got {raw.shape}")
    codes = cfa_pattern_codes(cfa_pattern)
    black = np.asarray(black_level_dn, dtype=float)
    if black.ndim == 0:
        black = np.full(4, float(black))
    if black.shape != (4,) or np.any(black < 0) or np.any(black >= white_level_dn):
        raise ValueError(f"dng: black_level_dn must be one value or 4 values in [0, white level "
                         f"{white_level_dn}), got {black_level_dn!r}")
    if not (0 < int(white_level_dn) <= 65535):
        raise ValueError(f"dng: white_level_dn must lie in (0, 65535], got {white_level_dn!r}")
    cm = np.eye(3) if color_matrix is None else np.asarray(color_matrix, dtype=float)
    if cm.shape != (3, 3):
        raise ValueError(f"dng: color_matrix must be (3, 3), got {cm.shape}")
    if path.exists() and not overwrite:
        raise FileExistsError(f"dng: {path} exists (pass overwrite=True to replace it)")

    integral_black = bool(np.all(black == np.round(black)))
    tags = [
        (33421, _SHORT, 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, _BYTE, 4, bytes(codes), True),  # CFAPattern
        (50706, _BYTE, 4, bytes((1, 4, 0, 0)), True),  # DNGVersion 1.4
        (50707, _BYTE, 4, bytes((1, 1, 0, 0)), True),  # DNGBackwardVersion 1.1
        (50708, _ASCII, 0, camera_model, True),  # UniqueCameraModel
        (271, _ASCII, 0, "gonio", True),  # Make
        (272, _ASCII, 0, camera_model, True),  # Model
        (50710, _BYTE, 3, bytes((0, 1, 2)), True),  # CFAPlaneColor
        (50711, _SHORT, 1, (1,), True),  # CFALayout: rectangular
        (50713, _SHORT, 2, (2, 2), True),  # BlackLevelRepeatDim
        (50714, _LONG, 4, tuple(int(b) for b in black), True) if integral_black
        else (50714, _RATIONAL, 4, _rationals(black), True),  # BlackLevel
        (50717, _LONG, 1, (int(white_level_dn),), True),  # WhiteLevel
        (50721, _SRATIONAL, 9, _rationals(cm, signed=True), True),  # ColorMatrix1
        (50778, _SHORT, 1, (ILLUMINANT_D65,), True),  # CalibrationIlluminant1
        (50728, _RATIONAL, 3, _rationals(as_shot_neutral), True),  # AsShotNeutral
        (_EXIF_PLACEHOLDER, _LONG, 1, (0,), True),  # becomes the ExifIFD pointer, see below
    ]
    if exposure_s is not None:
        tags.append((33434, _RATIONAL, 1, _rationals([exposure_s]), True))
    tags.sort(key=lambda t: t[0])

    with atomic_path(path) as tmp:  # tifffile opens by name
        tifffile.imwrite(tmp, raw, photometric="cfa", extratags=tags, metadata=None,
                         software=False, byteorder="<", subfiletype=0)
        with open(tmp, "r+b") as fh:
            _append_exif_ifd(fh, exposure_s, iso)
    log.debug("dng: wrote %s (%dx%d %s, black %s, white %d)", path, raw.shape[1], raw.shape[0],
              cfa_pattern, black.tolist(), white_level_dn)
    return path


def _append_exif_ifd(fh, exposure_s: float | None, iso: float | None) -> None:
    """Append an EXIF IFD at the end of the (little-endian, classic) TIFF in ``fh`` and
    turn IFD 0's placeholder entry into the ExifIFD pointer to it."""
    fh.seek(0)
    with tifffile.TiffFile(fh) as tif:
        entry = tif.pages.first.tags[_EXIF_PLACEHOLDER]
        entry_offset, value_offset = entry.offset, entry.valueoffset
    entries: list[tuple[int, int, int, bytes]] = []  # (tag, type, count, payload)
    if exposure_s is not None:
        entries.append((33434, _RATIONAL, 1, struct.pack("<2I", *_rationals([exposure_s]))))
    if iso is not None:
        entries.append((34855, _SHORT, 1, struct.pack("<H", int(round(min(max(iso, 0), 65535))))))
    entries.append((36864, _UNDEFINED, 4, b"0230"))  # ExifVersion 2.3
    fh.seek(0, os.SEEK_END)
    start = fh.tell()
    start += start % 2  # IFDs begin on a word boundary (TIFF 6.0, section 2)
    fh.seek(start)
    n = len(entries)
    data_at = start + 2 + 12 * n + 4
    ifd = [struct.pack("<H", n)]
    extra = b""
    for tag, typ, count, payload in entries:
        if len(payload) <= 4:
            ifd.append(struct.pack("<HHI", tag, typ, count) + payload.ljust(4, b"\0"))
        else:
            ifd.append(struct.pack("<HHII", tag, typ, count, data_at + len(extra)))
            extra += payload
    ifd.append(struct.pack("<I", 0))  # no next IFD
    fh.write(b"".join(ifd) + extra)
    fh.seek(entry_offset)
    fh.write(struct.pack("<H", _EXIF_IFD))
    fh.seek(value_offset)
    fh.write(struct.pack("<I", start))
