"""Camera captures -> linear signal rates: decode, HDR-merge the bracket, average an ROI.

One capture set (the raw files of one configuration: exposures × repeats) becomes the
signal rate of the sample's image [normalized units / s] in a region of interest — the
simple mode of image-based measurement, the camera's counterpart of a photocell reading,
reduced to BRDF values exactly like one (:mod:`processing.photocell`).

Stages a capture set does not need are skipped, with a log line: no HDR merge for a
single exposure. The mosaic is binned into 2×2 super-pixels (one value per CFA cell: no
demosaicing is needed for a grey ROI average). Linear ``.npy`` frames (what the runner
saves for an OpenCV camera's 16-bit frames) are read too; 8-bit frames must be linearized
first (:func:`processing.hdr.recover_response`, :func:`processing.hdr.linearize`). A file
that cannot be decoded is reported by name and the capture set is marked invalid; the rest
of the campaign is unaffected.

:func:`capture_rate` decodes only its ROI (``read_raw(..., roi=...)``): LibRaw unpacks the
whole file, but the normalization, super-pixels and saturation mask are computed on the
ROI's slice of the mosaic alone, with the values a whole-frame decode gives there.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .hdr import merge_hdr
from .raw import RawFormatError, RawImage, read_raw

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CaptureSettings:
    """How to turn raw files into rates.

    read_noise_e : RMS read noise [e⁻]; e_per_dn : conversion gain [e⁻/DN] (the radiometric
    calibration's, or the simulated sensor's defaults); roi_fraction : side of the central
    square ROI as a fraction of the shorter image side.
    """

    read_noise_e: float = 3.0
    e_per_dn: float = 1.5
    roi_fraction: float = 0.25


@dataclass(frozen=True)
class CaptureRate:
    """Rates [normalized units / s] of one capture set: one per repeat (NaN where unusable)."""

    rates: np.ndarray
    problems: tuple[str, ...]
    merged: bool


@dataclass(frozen=True)
class _Frame:
    """A linear frame saved by the runner as ``.npy`` (an OpenCV camera's), shaped like a RawImage."""

    mosaic: np.ndarray
    saturated: np.ndarray
    white_level: int = 65535
    black_levels: tuple = (0.0,)
    frame_shape: tuple[int, int] | None = None


def _read(path: str | Path, box: Callable[[int, int], tuple[int, int, int, int]] | None = None) -> _Frame | RawImage:
    """A raw file through :func:`read_raw`, or a linear ``.npy`` frame (values in [0, 1]).

    ``box``: a function of the frame's (height, width) giving the (row0, row1, col0, col1)
    to keep; the whole frame when None.
    """
    path = Path(path)
    if path.suffix.lower() != ".npy":
        return read_raw(path, roi=box)
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise RawFormatError(f"{path}: not a readable frame ({exc})") from None
    img = np.asarray(data, dtype=float)
    if img.ndim not in (2, 3) or not np.all(np.isfinite(img)):
        raise RawFormatError(f"{path}: expected a finite (H, W) or (H, W, C) frame, got shape {data.shape}")
    saturated = img >= 0.999
    if img.ndim == 3:  # a pixel with any clipped channel is saturated
        img, saturated = img.mean(axis=2), np.any(saturated, axis=2)
    shape = img.shape
    if box is not None:
        r0, r1, c0, c1 = box(*shape)
        img, saturated = img[r0:r1, c0:c1], saturated[r0:r1, c0:c1]
    return _Frame(img, saturated, frame_shape=shape)


def _superpixels(mosaic: np.ndarray) -> np.ndarray:
    h, w = (mosaic.shape[0] // 2) * 2, (mosaic.shape[1] // 2) * 2
    m = mosaic[:h, :w]
    return 0.25 * (m[0::2, 0::2] + m[0::2, 1::2] + m[1::2, 0::2] + m[1::2, 1::2])


def _saturated_superpixels(saturated: np.ndarray) -> np.ndarray:
    """Super-pixels with any saturated pixel (:func:`_superpixels` of the mask, > 0)."""
    h, w = (saturated.shape[0] // 2) * 2, (saturated.shape[1] // 2) * 2
    s = saturated[:h, :w]
    return s[0::2, 0::2] | s[0::2, 1::2] | s[1::2, 0::2] | s[1::2, 1::2]


def _roi(shape: tuple[int, ...], fraction: float) -> tuple[slice, slice]:
    side = max(1, int(round(min(shape) * fraction)))
    r0, c0 = (shape[0] - side) // 2, (shape[1] - side) // 2
    return slice(r0, r0 + side), slice(c0, c0 + side)


def _roi_box(fraction: float) -> Callable[[int, int], tuple[int, int, int, int]]:
    """The mosaic box (row0, row1, col0, col1) of the central ROI of super-pixels (:func:`_roi`
    of the super-pixel grid), as a function of the frame's (height, width): super-pixel k is
    mosaic rows/columns 2k, 2k + 1, so the box starts on a CFA cell."""
    def box(height: int, width: int) -> tuple[int, int, int, int]:
        rows, cols = _roi((height // 2, width // 2), fraction)
        return 2 * rows.start, 2 * rows.stop, 2 * cols.start, 2 * cols.stop
    return box


def capture_rate(files: Sequence[str | Path], exposures_s: Sequence[float], repeats: int,
                 settings: CaptureSettings = CaptureSettings()) -> CaptureRate:
    """The ROI signal rate of each repeat of a capture set.

    ``files`` are ordered exposure-major (exposure e, repeat r at index e·repeats + r), as the
    runner writes them. Only the ROI is decoded (module notes); a repeat whose files differ
    in size is reported as a problem.
    """
    exposures = np.asarray(exposures_s, dtype=float)
    if len(files) != len(exposures) * repeats:
        return CaptureRate(np.full(repeats, np.nan),
                           (f"expected {len(exposures) * repeats} files, found {len(files)}",), False)
    rates, problems = [], []
    merged = len(exposures) > 1
    box = _roi_box(settings.roi_fraction)
    for r in range(repeats):
        images, saturated, shapes, gain = [], [], [], None
        try:
            for e in range(len(exposures)):
                raw = _read(files[e * repeats + r], box)  # the ROI's super-pixels only
                images.append(_superpixels(raw.mosaic))
                saturated.append(_saturated_superpixels(raw.saturated))
                assert raw.frame_shape is not None  # read_raw and _read always record the frame's size
                shapes.append(raw.frame_shape)
                gain = (raw.white_level - float(np.mean(raw.black_levels))) * settings.e_per_dn
        except (RawFormatError, OSError) as exc:
            problems.append(str(exc))
            rates.append(np.nan)
            continue
        if len(set(shapes)) > 1:  # the same box of differently sized frames is not the same ROI
            sizes = ", ".join(f"{files[e * repeats + r]} {h}×{w}" for e, (h, w) in enumerate(shapes))
            problems.append(f"frames of one repeat differ in size: {sizes}")
            rates.append(np.nan)
            continue
        stack, sat_stack = np.stack(images), np.stack(saturated)  # the ROI's super-pixels
        if merged:
            assert gain is not None  # set by each of the (>= 2) exposures read above
            hdr = merge_hdr(stack, exposures, read_noise=settings.read_noise_e, gain=gain, saturated=sat_stack)
            # averaging only the pixels that stayed below saturation would bias the ROI low
            if hdr.no_valid.any():
                problems.append(f"{files[r]}: {int(hdr.no_valid.sum())} ROI pixel(s) saturated in every exposure; "
                                "add a shorter exposure to the bracket")
                rates.append(np.nan)
                continue
            rates.append(float(hdr.radiance.mean()))
        else:
            roi, sat = stack[0], sat_stack[0]
            if sat.any():
                problems.append(f"{files[r]}: {int(sat.sum())} ROI pixel(s) saturated; shorten the exposure")
                rates.append(np.nan)
                continue
            rates.append(float(roi.mean() / exposures[0]))
    return CaptureRate(np.asarray(rates), tuple(problems), merged)


@dataclass(frozen=True)
class RateMap:
    """Per-super-pixel signal rates of one capture set [normalized units / s], averaged over
    repeats: ``rate`` and ``variance`` (H/2, W/2); ``valid`` where at least one repeat had a
    usable (unsaturated, merged) value."""

    rate: np.ndarray
    variance: np.ndarray
    valid: np.ndarray
    problems: tuple[str, ...]


def capture_rate_map(files: Sequence[str | Path], exposures_s: Sequence[float], repeats: int,
                     settings: CaptureSettings = CaptureSettings()) -> RateMap:
    """The whole image's signal rates (every super-pixel a sample), for per-pixel BRDF values."""
    exposures = np.asarray(exposures_s, dtype=float)
    maps, problems = [], []
    for r in range(repeats):
        try:
            raws = [_read(files[e * repeats + r]) for e in range(len(exposures))]
        except (RawFormatError, OSError, IndexError) as exc:
            problems.append(str(exc))
            continue
        stack = np.stack([_superpixels(raw.mosaic) for raw in raws])
        sat = np.stack([_superpixels(raw.saturated.astype(float)) > 0 for raw in raws])
        if len(exposures) > 1:
            gain = (raws[0].white_level - float(np.mean(raws[0].black_levels))) * settings.e_per_dn
            hdr = merge_hdr(stack, exposures, read_noise=settings.read_noise_e, gain=gain, saturated=sat)
            maps.append(np.where(hdr.no_valid, np.nan, hdr.radiance))
        else:
            maps.append(np.where(sat[0], np.nan, stack[0] / exposures[0]))
    if not maps:
        return RateMap(np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0), bool), tuple(problems))
    m = np.stack(maps)
    valid = np.isfinite(m).any(axis=0)
    count = np.isfinite(m).sum(axis=0)
    filled = np.where(np.isfinite(m), m, 0.0)
    mean = np.where(valid, filled.sum(axis=0) / np.maximum(count, 1), np.nan)
    sq = np.where(np.isfinite(m), (m - mean) ** 2, 0.0).sum(axis=0)
    var = np.where(count > 1, sq / np.maximum(count - 1, 1) / np.maximum(count, 1), 0.0)
    return RateMap(mean, np.where(valid, var, np.nan), valid, tuple(problems))
