"""High dynamic range from exposure brackets: noise-weighted merge of linear images, and
camera-response recovery for 8-bit cameras.

Linear merge (:func:`merge_hdr`). Each image k is a normalized linear frame x_k (0 = black,
1 = white level; :func:`processing.raw.read_raw`) taken with exposure t_k of a static scene,
x_k = R·t_k + noise, R the signal rate [normalized units / s]. The noise model (EMVA 1288)
in electrons: shot noise on the signal plus read noise,

    Var(x_k) = (gain · μ_k + read_noise²) / gain²,   μ_k = R·t_k,

with ``gain`` the electrons per normalized unit (the charge between black and white level:
(white − black) DN × e⁻/DN) and ``read_noise`` in e⁻ RMS. The estimate is the
inverse-variance weighted mean of the per-exposure rates x_k/t_k,

    R = Σ (t_k/V_k) x_k / Σ (t_k²/V_k),   Var(R) = 1 / Σ (t_k²/V_k),   V_k = Var(x_k).

The variances are first taken at the measured values (μ_k = max(x_k, 0)), then — because
weights from the measurement itself favour low readings and bias the mean low — recomputed
at the predicted μ_k = R·t_k and the merge repeated (``iterations``).

Exposures are left out per pixel where they are saturated (x_k >= ``saturation``, or
marked in ``saturated``) or near black (x_k <= ``black_threshold``, default 3 read-noise σ),
where the black level and the response are least trustworthy. Then:

- a pixel saturated in every exposure has no estimate: it is flagged in ``no_valid`` and
  holds the lower bound R = saturation / min t_k with variance R² (finite, never inf/NaN);
- a pixel near black in every unsaturated exposure (a dark pixel, R ≈ 0) takes the longest
  unsaturated exposure alone — the most sensitive one — and is flagged in ``dark``.

8-bit cameras (:func:`recover_response`, :func:`linearize`): Debevec & Malik 1997 through
OpenCV's ``createCalibrateDebevec`` (8-bit input only, docs/hardware.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

__all__ = ["HDRResult", "merge_hdr", "recover_response", "linearize"]

#: Default black threshold in read-noise σ: below 3σ a reading is mostly noise.
BLACK_SIGMAS = 3.0


@dataclass(frozen=True)
class HDRResult:
    """A merged exposure bracket.

    Attributes
    ----------
    radiance : ndarray (...) float64
        Signal rate R [normalized units per second]: the normalized value a 1 s exposure
        would read.
    variance : ndarray (...) float64
        Var(R) from the noise model [(normalized units / s)²].
    no_valid : ndarray (...) bool
        Saturated in every exposure (R is a lower bound).
    dark : ndarray (...) bool
        Near black in every unsaturated exposure (R from the longest one alone).
    exposures_used : ndarray (...) int
        Exposures merged per pixel.
    """

    radiance: np.ndarray
    variance: np.ndarray
    no_valid: np.ndarray
    dark: np.ndarray
    exposures_used: np.ndarray


def merge_hdr(images: npt.ArrayLike, exposures_s: npt.ArrayLike, *, read_noise: float | np.ndarray,
              gain: float | np.ndarray, saturation: float = 0.95, black_threshold: float | None = None,
              saturated: npt.ArrayLike | None = None, iterations: int = 2) -> HDRResult:
    """Merge a bracket of normalized linear images (module notes).

    Parameters
    ----------
    images : array_like (K, ...) or sequence of K arrays (...)
        Normalized linear images of a static scene (0 = black, 1 = white level).
    exposures_s : array_like (K,)
        Exposure times, s (> 0).
    read_noise : float or array broadcastable to (...)
        RMS read noise, e⁻ (> 0).
    gain : float or array broadcastable to (...)
        Electrons per normalized unit, e⁻ (> 0): (white − black) DN × e⁻/DN — per pixel for
        a raw mosaic whose colours have different black levels.
    saturation : float
        Readings at or above this are saturated (normalized units, in (0, 1]).
    black_threshold : float, optional
        Readings at or below this are near black; default 3·read_noise/gain.
    saturated : array_like (K, ...) bool, optional
        Extra per-exposure exclusions (e.g. ``RawImage.saturated``).
    iterations : int
        Passes with variances at the predicted signal (>= 0).

    Returns
    -------
    HDRResult
    """
    x = np.asarray(images, dtype=float)
    t = np.asarray(exposures_s, dtype=float)
    if t.ndim != 1 or t.size == 0 or x.shape[:1] != t.shape:
        raise ValueError("merge_hdr: need one exposure time per image; "
                         f"got {t.shape} times for images of shape {x.shape}")
    if not np.all(np.isfinite(t) & (t > 0)):
        raise ValueError(f"merge_hdr: exposure times must be finite and > 0 s, got {t.tolist()}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"merge_hdr: images hold {int((~np.isfinite(x)).sum())} non-finite value(s)")
    noise = {}
    for key, value in (("read_noise", read_noise), ("gain", gain)):
        arr = np.asarray(value, dtype=float)
        try:
            np.broadcast_to(arr, x.shape[1:])
        except ValueError:
            raise ValueError(f"merge_hdr: {key} of shape {arr.shape} "
                             f"does not broadcast to the image shape {x.shape[1:]}") from None
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise ValueError(f"merge_hdr: {key} must be finite and > 0, got {value!r}")
        noise[key] = arr
    read_noise, gain = noise["read_noise"], noise["gain"]
    if not (0 < saturation <= 1):
        raise ValueError(f"merge_hdr: saturation must lie in (0, 1], got {saturation!r}")
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise ValueError(f"merge_hdr: iterations must be an integer >= 0, got {iterations!r}")
    thr = BLACK_SIGMAS * read_noise / gain if black_threshold is None else np.asarray(black_threshold, dtype=float)
    if not np.all(thr < saturation):
        raise ValueError(f"merge_hdr: black_threshold {np.max(thr)!r} must lie below saturation {saturation!r}")
    clipped = x >= saturation
    if saturated is not None:
        extra = np.asarray(saturated, dtype=bool)
        if extra.shape != x.shape:
            raise ValueError(f"merge_hdr: saturated has shape {extra.shape}, the images {x.shape}")
        clipped = clipped | extra
    tt = t.reshape((-1,) + (1,) * (x.ndim - 1))

    def variance(mu: np.ndarray) -> np.ndarray:
        return (gain * np.maximum(mu, 0.0) + read_noise**2) / gain**2

    unsat = ~clipped
    no_valid = ~np.any(unsat, axis=0)
    usable = unsat & (x > thr)
    dark = ~np.any(usable, axis=0) & ~no_valid
    # dark pixels: only the longest unsaturated exposure (argmax over t among unsaturated)
    longest = np.argmax(np.where(unsat, tt, -np.inf), axis=0)
    pick = np.arange(len(t)).reshape(tt.shape) == longest[None]
    usable = np.where(dark[None], unsat & pick, usable)

    if len(t) == 1:
        log.info("merge_hdr: a single exposure (%g s): HDR merge skipped, rate = x / t", t[0])
        iterations = 0

    def merge(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.where(usable, tt * tt / v, 0.0)
        total = w.sum(axis=0)
        safe = np.where(total > 0, total, 1.0)
        rate = np.where(usable, tt / v * x, 0.0).sum(axis=0) / safe
        return rate, 1.0 / safe

    rate, var = merge(variance(x))
    for _ in range(int(iterations)):
        rate, var = merge(variance(rate[None] * tt))
    bound = saturation / t.min()
    rate = np.where(no_valid, bound, rate)
    var = np.where(no_valid, bound * bound, var)
    used = usable.sum(axis=0)
    log.debug("merge_hdr: %d exposures, %d pixels without a valid exposure, %d dark", len(t),
              int(no_valid.sum()), int(dark.sum()))
    return HDRResult(radiance=rate, variance=var, no_valid=no_valid, dark=dark, exposures_used=used)


def _as_u8_stack(images_u8: Iterable[npt.ArrayLike], where: str) -> tuple[list[np.ndarray], bool]:
    imgs = [np.asarray(im) for im in images_u8]
    if not imgs:
        raise ValueError(f"{where}: no images")
    for k, im in enumerate(imgs):
        if im.dtype != np.uint8:
            raise ValueError(f"{where}: image {k} is {im.dtype}; Debevec calibration takes 8-bit images (uint8) only")
        if im.shape != imgs[0].shape or im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[-1] != 3):
            raise ValueError(f"{where}: images must all be (H, W) or (H, W, 3) of one shape; image {k} is {im.shape}, "
                             f"image 0 {imgs[0].shape}")
    return imgs, imgs[0].ndim == 2


def recover_response(images_u8: Sequence[np.ndarray], exposures_s: npt.ArrayLike, *, samples: int = 70,
                     smoothness: float = 10.0, random: bool = False) -> np.ndarray:
    """Camera response of an 8-bit camera from an exposure bracket (Debevec & Malik 1997).

    Parameters
    ----------
    images_u8 : sequence of K arrays (H, W) or (H, W, 3) uint8
        The bracket (a static scene).
    exposures_s : array_like (K,)
        Exposure times, s.
    samples : int
        Pixel locations OpenCV samples.
    smoothness : float
        Debevec's λ, the weight of the smoothness term.
    random : bool
        Random sample locations instead of a regular grid.

    Returns
    -------
    ndarray (256, C) float32
        Relative exposure (irradiance × time) per pixel value and channel, C = 1 or 3;
        defined up to one factor per channel (OpenCV fixes response[128] = 1).
    """
    import cv2  # deferred: processing must import without camera libraries

    imgs, mono = _as_u8_stack(images_u8, "recover_response")
    t = np.asarray(exposures_s, dtype=np.float32)
    if t.shape != (len(imgs),) or not np.all(np.isfinite(t) & (t > 0)):
        raise ValueError(f"recover_response: need {len(imgs)} finite exposure times > 0 s, "
                         f"got {np.asarray(exposures_s).tolist()}")
    if mono:  # OpenCV calibrates 3-channel images; a grey bracket goes in as three equal planes
        imgs = [np.repeat(im[..., None], 3, axis=-1) for im in imgs]
    response = cv2.createCalibrateDebevec(int(samples), float(smoothness), bool(random)).process(imgs, t)
    response = np.asarray(response, dtype=np.float32).reshape(256, 3)
    return response[:, :1] if mono else response


def linearize(images_u8: npt.ArrayLike, response: npt.ArrayLike) -> np.ndarray:
    """Map 8-bit pixel values through a recovered response: relative exposure, float32.

    Parameters
    ----------
    images_u8 : array (H, W) or (H, W, 3) uint8, or a sequence of them
    response : array (256, C) or (256,)
        From :func:`recover_response` (C = 1 for grey, 3 for colour images).

    Returns
    -------
    ndarray float32, the shape of ``images_u8``
        Divide by the exposure time for a relative radiance. Values 0 and 255 are clipped
        readings; their linear values are bounds, not measurements.
    """
    imgs = np.asarray(images_u8)
    if imgs.dtype != np.uint8:
        raise ValueError(f"linearize: images must be uint8, got {imgs.dtype}")
    lut = np.asarray(response, dtype=np.float32)
    lut = lut[:, None] if lut.ndim == 1 else lut
    if lut.ndim != 2 or lut.shape[0] != 256 or not np.all(np.isfinite(lut)):
        raise ValueError(f"linearize: response must be a finite (256, C) table, got shape {np.shape(response)}")
    if lut.shape[1] == 1:
        return lut[imgs, 0]
    if imgs.shape[-1] != lut.shape[1]:
        raise ValueError(f"linearize: a {lut.shape[1]}-channel response needs images with {lut.shape[1]} channels "
                         f"on the last axis, got shape {imgs.shape}")
    return np.take_along_axis(lut, imgs.reshape(-1, lut.shape[1]).astype(np.intp), axis=0).reshape(imgs.shape)
