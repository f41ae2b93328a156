"""Camera raw files (DNG, CR2, NEF, …) as linear sensor values, via rawpy (LibRaw).

:func:`read_raw` returns the visible CFA mosaic normalized per pixel by the black level of
its colour and the white level,

    x = (raw − black[c]) / (white − black[c]),     c = the pixel's colour index,

so 0 is the black level and 1 the white level; values below 0 (read noise around black)
are kept, because clipping them would bias dark means. The black levels come from
rawpy's ``black_level_per_channel``, which LibRaw orders **by colour index** (0 R, 1 G,
2 B, 3 the second G of ``color_desc`` "RGBG"), *not* by position in the 2×2 pattern: a
pixel's black level is ``black[raw_colors_visible]``. (For a DNG written with GBRG and
per-position blacks (b0, b1, b2, b3), LibRaw reports (b2, b3, b1, b0).)

``demosaic=True`` also returns LibRaw's demosaiced image in the camera's raw colour space,
linear (docs/hardware.md: gamma (1, 1), no auto brightness, unit white balance, 16 bits,
``adjust_maximum_thr=0`` — the default 0.75 rescales silently), normalized the same way.
LibRaw subtracts each colour's black but scales every colour by 1/(white − min black); to
make the result exactly the per-colour normalization above, the mosaic handed to LibRaw is
first rescaled per colour (raw' = black[c] + (raw − black[c]) · (white − min black)/(white − black[c])).
Demosaiced values are clipped to [0, 1] by LibRaw.

``roi=(row0, row1, col0, col1)`` decodes a box of the visible frame only — the fast path of
an ROI average (:mod:`processing.captures`): LibRaw still unpacks the whole file (that is
the decode every reader pays), but the colour indices, black-level subtraction,
normalization and saturation mask are computed on the box's slice of the uint16 mosaic, and
no full-frame array is made. The box may start at any row and column: its colours are the
CFA pattern read from the box's offset (rawpy's ``raw_colors_visible`` is the pattern
``raw_pattern`` tiled from the top-left corner of the *full* raw image, margins included),
and the values are those of the full-frame decode at the same pixels, bit for bit.

The normalization is computed in float32 when the levels are integers below 2²⁴ (LibRaw's
always are): raw − black and white − black are then exact, and the correctly rounded
float32 quotient equals the float64 quotient rounded to float32 — the quotient a/b of
integers with b < 2²⁴ is never within a float64 rounding of a float32 rounding midpoint
without being on it, so the two roundings cannot disagree.

rawpy and cv2 are imported inside the functions that need them: importing
:mod:`processing` must not pull in camera libraries.
"""

from __future__ import annotations

import logging
import operator
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

__all__ = ["RawImage", "RawFormatError", "read_raw", "roi_mean", "RoiStats"]


class RawFormatError(ValueError):
    """A file LibRaw cannot decode as a camera raw; the message names the file."""


@dataclass(frozen=True)
class RawImage:
    """A decoded raw frame.

    Attributes
    ----------
    path : Path
        The file.
    mosaic : ndarray (H, W) float32
        Normalized linear CFA values (module notes): 0 = black level, 1 = white level.
    colors : ndarray (H, W) uint8
        Colour index of every pixel (LibRaw's ``raw_colors_visible``; indices into
        ``color_desc``).
    cfa_pattern : ndarray (2, 2) uint8 or None
        Colour indices of the top-left pattern block (``raw_pattern``; 6×6 for X-Trans);
        None for a monochrome sensor.
    cfa_name : str
        The pattern as letters, row-major, e.g. "RGGB" ("" for monochrome).
    color_desc : str
        Letter of each colour index, e.g. "RGBG".
    saturated : ndarray (H, W) bool
        raw >= white level.
    black_levels : ndarray (4,) float
        Black level per colour index, DN.
    white_level : int
        Saturation level, DN.
    exposure_s : float or None
        Exposure time from the file's EXIF, s (None when the file has none).
    iso : float or None
        ISO speed from EXIF.
    rgb : ndarray (H, W, 3) float32 or None
        Demosaiced, normalized linear image in camera RGB (``demosaic=True`` only).
    roi : (row0, row1, col0, col1) or None
        The box of the visible frame that ``mosaic``, ``colors``, ``saturated`` and ``rgb``
        cover ((0, H, 0, W) for a whole-frame decode; None for an image made by hand,
        meaning the whole frame).
    frame_shape : (int, int) or None
        (height, width) of the file's visible frame.

    With ``read_raw(path, roi=...)`` the arrays are the box's only (H, W above are the box's
    sides); :func:`roi_mean` takes its box in frame coordinates either way.
    """

    path: Path
    mosaic: np.ndarray
    colors: np.ndarray
    cfa_pattern: np.ndarray | None
    cfa_name: str
    color_desc: str
    saturated: np.ndarray
    black_levels: np.ndarray
    white_level: int
    exposure_s: float | None
    iso: float | None
    rgb: np.ndarray | None = None
    roi: tuple[int, int, int, int] | None = None
    frame_shape: tuple[int, int] | None = None

    def channel_of(self, letter: str) -> np.ndarray:
        """Mask (H, W) of the pixels whose colour is ``letter`` ("R", "G" or "B"; "G" covers both greens)."""
        idx = [i for i, ch in enumerate(self.color_desc) if ch == letter.upper()]
        if not idx:
            raise ValueError(f"{self.path}: no colour {letter!r} in this sensor's colours {self.color_desc!r}")
        return np.isin(self.colors, idx)


def read_raw(path: str | os.PathLike[str], *, demosaic: bool = False,
             roi: tuple[int, int, int, int] | Callable[[int, int], tuple[int, int, int, int]] | None = None
             ) -> RawImage:
    """Decode a camera raw file into normalized linear values (module notes).

    Parameters
    ----------
    path : path-like
        A raw file LibRaw reads (DNG, CR2, NEF, ARW, …).
    demosaic : bool
        Also compute the demosaiced linear RGB image (``RawImage.rgb``; LibRaw demosaics
        the whole frame, the box of ``roi`` is cut from it).
    roi : (row0, row1, col0, col1) or callable, optional
        Decode only this half-open box [row0, row1) × [col0, col1) of the visible frame
        (module notes); a callable is given the frame's (height, width) and returns the box.
        The RawImage's arrays then cover the box only (``RawImage.roi``).

    Returns
    -------
    RawImage

    Raises
    ------
    FileNotFoundError
        No such file.
    RawFormatError
        LibRaw cannot open or unpack the file, or its levels make no sense (white level
        not above every black level); the message names the file.
    ValueError
        ``roi`` is empty or not inside the visible frame (the message names the file).
    """
    import rawpy  # deferred: processing must import without camera libraries

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"raw file {path}: no such file")
    try:
        with rawpy.imread(str(path)) as raw:
            return _decode(raw, path, demosaic, rawpy, roi)
    except rawpy.LibRawError as exc:
        raise RawFormatError(f"raw file {path}: LibRaw cannot decode it ({type(exc).__name__}: {_message(exc)}); "
                             "expected a camera raw or DNG file") from None


def _message(exc: BaseException) -> str:
    arg = exc.args[0] if exc.args else ""
    return arg.decode(errors="replace") if isinstance(arg, bytes) else str(arg)


def _decode(raw: Any, path: Path, demosaic: bool, rawpy: Any,
            roi: tuple[int, int, int, int] | Callable[[int, int], tuple[int, int, int, int]] | None) -> RawImage:
    visible = raw.raw_image_visible  # a view of LibRaw's buffer; the first access unpacks the file
    h, w = visible.shape[:2]
    box = _check_box(roi(h, w) if callable(roi) else roi, h, w, f"read_raw {path}") if roi is not None else (0, h, 0, w)
    r0, r1, c0, c1 = box
    pattern = raw.raw_pattern
    if pattern is not None:
        pattern = np.asarray(pattern).astype(np.uint8)
        sizes = raw.sizes
        at = (r0 + sizes.top_margin, c0 + sizes.left_margin, r1 - r0, c1 - c0)  # in the full raw image
        colors = _tile(pattern, *at)
    else:  # not a flat CFA image: rawpy raises its own error here, as it always did
        colors = np.asarray(raw.raw_colors_visible)[r0:r1, c0:c1].astype(np.uint8)
    black = np.asarray(raw.black_level_per_channel, dtype=float)
    white = int(raw.white_level)
    if black.shape != (4,) or not np.all(white > black):
        raise RawFormatError(f"raw file {path}: white level {white} must exceed every black level {black.tolist()}")
    desc = raw.color_desc.decode(errors="replace") if isinstance(raw.color_desc, bytes) else str(raw.color_desc)
    cfa_name = "".join(desc[i] for i in pattern.ravel()) if pattern is not None else ""
    part = visible[r0:r1, c0:c1]  # uint16, no copy: everything below is the box's size
    # Integer levels below 2**24 (LibRaw's are integers): raw − black and white − black are
    # exact in float32 and the one rounding, of the quotient, is the float64 quotient's
    # rounded to float32, bit for bit (module notes); anything else is computed in float64.
    ftype = np.float32 if white < 2**24 and np.all(black == np.rint(black)) else np.float64
    if pattern is not None:
        pix_black = _tile(black.astype(ftype)[pattern], *at)  # = black[colors], without a gather
    else:
        pix_black = black.astype(ftype)[colors]
    mosaic = ((part - pix_black) / (white - pix_black)).astype(np.float32, copy=False)
    saturated = part >= white
    other = raw.other
    exposure = _float32_value(other.shutter_speed)
    iso = _float32_value(other.iso_speed)
    rgb = None
    if demosaic:  # last: it rewrites LibRaw's buffer, which ``visible`` is a view of
        rgb = _demosaic(raw, black, white, rawpy)
        if box != (0, h, 0, w):
            rgb = np.ascontiguousarray(rgb[r0:r1, c0:c1])
    log.debug("raw: read %s (%dx%d %s, box %s, black %s, white %d, exposure %s s)", path, w, h, cfa_name or "mono",
              box, black.tolist(), white, exposure)
    return RawImage(path=path, mosaic=mosaic, colors=colors, cfa_pattern=pattern, cfa_name=cfa_name, color_desc=desc,
                    saturated=saturated, black_levels=black, white_level=white, exposure_s=exposure, iso=iso, rgb=rgb,
                    roi=box, frame_shape=(h, w))


def _check_box(roi: Any, h: int, w: int, where: str) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) as ints, a non-empty box inside h × w."""
    try:
        r0, r1, c0, c1 = (operator.index(v) for v in roi)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: roi must be four integers (row0, row1, col0, col1), got {roi!r}") from None
    if not (0 <= r0 < r1 <= h and 0 <= c0 < c1 <= w):
        raise ValueError(f"{where}: roi (row0, row1, col0, col1) = {(r0, r1, c0, c1)} must be a non-empty box "
                         f"inside the {h}×{w} visible frame")
    return r0, r1, c0, c1


def _tile(pattern: np.ndarray, row: int, col: int, height: int, width: int) -> np.ndarray:
    """Colour indices of a height × width box whose top-left pixel is at (row, col) of the
    full raw image: ``raw_pattern`` repeats from the full image's (0, 0) (rawpy's
    ``raw_colors``), so the box starts at pattern cell (row mod n, col mod m)."""
    n, m = pattern.shape
    start = np.roll(pattern, (-(row % n), -(col % m)), axis=(0, 1))
    return np.ascontiguousarray(np.tile(start, (-(-height // n), -(-width // m)))[:height, :width])


def _float32_value(v: float) -> float | None:
    """LibRaw keeps EXIF numbers as float32: 1/100 s comes back as 0.009999999776. The
    shortest decimal that round-trips in float32 is the value the camera wrote."""
    v = float(v)
    if not np.isfinite(v) or v <= 0:
        return None
    return float(str(np.float32(v)))


def _demosaic(raw: Any, black: np.ndarray, white: int, rawpy: Any) -> np.ndarray:
    # LibRaw: out = (raw − black[c]) / (white − min black), per pixel before demosaicing.
    # Rescale the mosaic in LibRaw's buffer so that out = (raw − black[c]) / (white − black[c]).
    full = raw.raw_image  # writable view of LibRaw's buffer (margins included)
    b = black[np.asarray(raw.raw_colors)]
    k = (white - black.min()) / (white - b)
    full[...] = np.clip(np.rint(b + (full - b) * k), 0, 65535).astype(np.uint16)
    rgb = raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, user_wb=[1, 1, 1, 1],
                          output_color=rawpy.ColorSpace.raw, adjust_maximum_thr=0, user_flip=0)
    return (rgb.astype(np.float32) / np.float32(65535.0))


@dataclass(frozen=True)
class RoiStats:
    """Mean of a region of interest, per channel.

    Attributes
    ----------
    mean : ndarray (C,) or ()
        Mean normalized value of the unsaturated pixels (per colour R, G, B for a raw mosaic,
        per channel for an (H, W, C) image).
    std_error : ndarray
        Standard error of the mean (sample std / √count; inf for a single pixel).
    count : ndarray of int
        Pixels averaged.
    saturated : ndarray of int
        Pixels left out because they were saturated.
    """

    mean: np.ndarray
    std_error: np.ndarray
    count: np.ndarray
    saturated: np.ndarray


def roi_mean(image: "RawImage | npt.ArrayLike", roi: tuple[int, int, int, int], *,
             saturated: npt.ArrayLike | None = None) -> RoiStats:
    """Mean over a rectangular region — the simple mode: no demosaicing, no merge.

    Parameters
    ----------
    image : RawImage or array (H, W) or (H, W, C)
        A decoded raw (averaged per colour R, G, B over its mosaic, both greens together,
        saturated pixels left out) or a normalized linear image.
    roi : (row0, row1, col0, col1)
        Half-open pixel bounds [row0, row1) × [col0, col1), inside the image; for a RawImage
        in coordinates of the visible frame, inside the box it was decoded for
        (``read_raw(path, roi=box)`` then ``roi_mean(image, box)`` is the fast path).
    saturated : array (H, W) bool, optional
        Pixels to leave out of an array image (a RawImage brings its own mask).

    Raises
    ------
    ValueError
        ROI outside the image or empty, or a channel with no unsaturated pixel in it.
    """
    box = None  # the part of the frame a RawImage decoded with read_raw(..., roi=...) holds
    if isinstance(image, RawImage):
        data, sat, where = image.mosaic, image.saturated, str(image.path)
        groups = [image.channel_of(ch) for ch in "RGB"] if image.cfa_name else [np.ones(data.shape, bool)]
        if image.roi is not None and tuple(image.roi) != (0, data.shape[0], 0, data.shape[1]):
            box = tuple(image.roi)
    else:
        data, where = np.asarray(image, dtype=float), "image"
        if data.ndim not in (2, 3):
            raise ValueError(f"roi_mean: image must be (H, W) or (H, W, C), got shape {data.shape}")
        sat = np.zeros(data.shape[:2], bool) if saturated is None else np.asarray(saturated, dtype=bool)
        if sat.shape != data.shape[:2]:
            raise ValueError(f"roi_mean: saturated mask has shape {sat.shape}, the image {data.shape[:2]}")
        groups = None
    r0, r1, c0, c1 = (int(v) for v in roi)
    h, w = data.shape[:2]
    if box is not None:
        r0, r1, c0, c1 = r0 - box[0], r1 - box[0], c0 - box[2], c1 - box[2]
        if not (0 <= r0 < r1 <= h and 0 <= c0 < c1 <= w):
            raise ValueError(f"roi_mean {where}: roi (row0, row1, col0, col1) = {tuple(roi)} must be a non-empty box "
                             f"inside the box {box} this image was decoded for (read_raw(..., roi=...))")
    elif not (0 <= r0 < r1 <= h and 0 <= c0 < c1 <= w):
        raise ValueError(f"roi_mean {where}: roi (row0, row1, col0, col1) = {tuple(roi)} "
                         f"must be a non-empty box inside {h}×{w}")
    d, s = data[r0:r1, c0:c1], sat[r0:r1, c0:c1]
    if groups is not None:
        masks = [g[r0:r1, c0:c1] for g in groups]
        planes = [(d, m & ~s, m & s) for m in masks]
    elif d.ndim == 2:
        planes = [(d, ~s, s)]
    else:
        planes = [(d[..., c], ~s, s) for c in range(d.shape[-1])]
    mean, err, count, n_sat = [], [], [], []
    for k, (plane, use, dropped) in enumerate(planes):
        n = int(use.sum())
        if n == 0:
            raise ValueError(f"roi_mean {where}: channel {k} has no unsaturated pixel in roi {tuple(roi)} "
                             f"({int(dropped.sum())} saturated); use a shorter exposure")
        v = plane[use].astype(float)
        mean.append(v.mean())
        err.append(v.std(ddof=1) / np.sqrt(n) if n > 1 else np.inf)  # one pixel: no scatter to go by
        count.append(n)
        n_sat.append(int(dropped.sum()))
    squeeze = groups is None and d.ndim == 2
    pick = (lambda a: np.asarray(a[0])) if squeeze else np.asarray
    return RoiStats(mean=pick(mean), std_error=pick(err), count=pick(count), saturated=pick(n_sat))
