"""ChArUco boards in calibration images: reading the images and finding the board.

The board's description (:class:`BoardSpec`), its ``cv2.aruco.CharucoBoard`` and its frame
are :mod:`processing.charuco`'s, shared with the simulator that renders it; here the board is
read from a calibration file's ``[board]`` table (:func:`board_from_table`) and found in
images. Detection is OpenCV 5's (docs/hardware.md):
``cv2.aruco.CharucoDetector(board).detectBoard(img)`` then ``board.matchImagePoints(corners, ids)``
for the board-frame coordinates (origin at the top-left outer corner, x along the columns of
squares, y along the rows, z into the board).

Every failure says which image and why: blank, saturated, no markers, markers but no ChArUco
corners (a wrong board size or legacy flag: OpenCV is silent about it), too few corners,
corners on one line. OpenCV is imported when a board is made, not with this module.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from drivers.config import ConfigError, Table
from processing.charuco import BoardSpec, charuco_board

from .files import CalibrationError

log = logging.getLogger(__name__)

#: An image whose 0.5–99.5 percentile range is below this fraction of full scale shows
#: nothing (lens cap, lamp off): 10 DN of 255.
BLANK_RANGE_FRACTION = 0.04
#: An image with more than this fraction of its pixels at full scale is overexposed: clipped
#: white bleeds into the black squares and biases the corners.
SATURATED_FRACTION = 0.5
#: Minimum ChArUco corners for a view (a homography needs 4; 6 leaves some redundancy).
MIN_CORNERS = 6
#: Corners whose second principal extent is below this fraction of a square lie on a line.
COLLINEAR_FRACTION = 0.25


def board_from_table(t: Table) -> BoardSpec:
    """The board of a calibration file's ``[board]`` table (as :meth:`BoardSpec.to_body` writes it).

    Raises
    ------
    ConfigError
        A missing, mistyped or unknown key, or values :class:`BoardSpec` refuses.
    """
    try:
        spec = BoardSpec(t.get("squares_x", int), t.get("squares_y", int), t.get("square_m", float),
                         t.get("marker_m", float), t.get("dictionary", str), t.get("legacy", bool))
    except ValueError as exc:
        raise ConfigError(t.path, t.where, str(exc)) from None
    t.finish()
    return spec


@lru_cache(maxsize=8)
def _detector(spec: BoardSpec) -> Any:
    import cv2

    return cv2.aruco.CharucoDetector(charuco_board(spec))


@dataclass(frozen=True, eq=False)
class Detection:
    """The board found in one image.

    Attributes
    ----------
    name : str
        The image's name (file path) for messages.
    image_size : (int, int)
        (width, height), px.
    ids : array (N,) int
        ChArUco corner ids.
    corners_px : array (N, 2)
        Sub-pixel image positions (u, v) of the corners, px (integer = pixel centre).
    object_m : array (N, 3)
        The same corners in the board frame, m (z = 0).
    markers : int
        ArUco markers detected.
    """

    name: str
    image_size: tuple[int, int]
    ids: np.ndarray
    corners_px: np.ndarray
    object_m: np.ndarray
    markers: int


def load_image(path: str | Path) -> np.ndarray:
    """A calibration image as an array (H, W) or (H, W, C): PNG/JPEG/TIFF through
    ``cv2.imread`` (unchanged bit depth), ``.npy`` through numpy, DNG/raw through rawpy
    (linear, if rawpy is installed)."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such image file")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            image = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise CalibrationError(f"{path}: not a numpy array file ({exc})") from None
    elif suffix in (".dng", ".nef", ".cr2", ".cr3", ".arw", ".raf", ".orf", ".rw2"):
        image = _load_raw(path)
    else:
        import cv2

        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise CalibrationError(f"{path}: cv2.imread cannot read it "
                                   "(expected PNG, JPEG, TIFF, .npy, or a DNG with rawpy)")
    if (image.ndim not in (2, 3) or image.shape[0] < 8 or image.shape[1] < 8
            or (image.ndim == 3 and image.shape[2] not in (1, 3, 4))):
        raise CalibrationError(f"{path}: expected an image (H, W) or (H, W, 1|3|4), "
                               f"got an array of shape {image.shape}")
    return image


def _load_raw(path: Path) -> np.ndarray:
    try:
        import rawpy
    except ImportError:
        raise CalibrationError(f"{path}: reading raw files needs rawpy (pip install 'gonio[camera]')") from None
    try:
        with rawpy.imread(str(path)) as raw:
            # linear, no auto brightness, no rescaling (adjust_maximum_thr=0, docs/hardware.md)
            return raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16, user_wb=[1, 1, 1, 1],
                                   output_color=rawpy.ColorSpace.raw, adjust_maximum_thr=0)
    except (rawpy.LibRawError, OSError) as exc:
        raise CalibrationError(f"{path}: rawpy cannot decode it ({exc})") from None


def _gray(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 3:
        a = a[..., :3].mean(axis=-1) if a.shape[2] >= 3 else a[..., 0]
    return a


def _full_scale(image: np.ndarray) -> float | None:
    if image.dtype == np.uint8:
        return 255.0
    if image.dtype == np.uint16:
        # 10-, 12- and 14-bit sensors deliver in 16-bit containers: full scale is the
        # smallest 2^b − 1 (b >= 8) that holds the image
        top = int(image.max())
        return float(2 ** max(8, top.bit_length()) - 1)
    if np.issubdtype(image.dtype, np.floating) and np.nanmax(image) <= 1.0:
        return 1.0
    return None  # an unscaled float or integer image: no full scale to clip at


def exposure_problem(image: np.ndarray) -> str | None:
    """Why an image cannot show a board (blank, saturated, not finite), or None."""
    a = np.asarray(image)
    if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
        return f"pixel type {a.dtype} is not a real number type"
    if not np.all(np.isfinite(a)):
        return "holds NaN or infinite pixels"
    g = _gray(a).astype(float)
    full = _full_scale(a)
    scale = full if full is not None else max(float(np.abs(g).max()), np.finfo(float).tiny)
    if full is not None:
        clipped = float(np.mean(_gray(a) >= full))
        if clipped > SATURATED_FRACTION:
            return (f"saturated: {100 * clipped:.0f}% of the pixels at full scale {full:g} "
                    f"(expected <= {100 * SATURATED_FRACTION:.0f}%)")
    lo, hi = np.percentile(g, [0.5, 99.5])
    if hi - lo < BLANK_RANGE_FRACTION * scale:
        return (f"blank: pixel values span only {hi - lo:.3g} (0.5-99.5 percentile) of full scale {scale:g} "
                f"(expected >= {100 * BLANK_RANGE_FRACTION:.0f}%)")
    return None


def to_gray8(image: np.ndarray) -> np.ndarray:
    """8-bit grey for the detector: uint8 as is, anything else scaled so that its 99.9th
    percentile is 255 (a 12- or 14-bit image in 16 bits would otherwise be nearly black)."""
    g = _gray(image)
    if g.dtype == np.uint8:
        return np.ascontiguousarray(g)
    g = g.astype(float)
    top = float(np.percentile(g, 99.9))
    if not top > 0:
        top = 1.0
    return np.clip(np.rint(g * (255.0 / top)), 0, 255).astype(np.uint8)


def detect(image: np.ndarray, spec: BoardSpec, name: str = "image", *, min_corners: int = MIN_CORNERS) -> Detection:
    """Find the board's ChArUco corners in an image.

    Raises
    ------
    CalibrationError
        Naming the image: blank or saturated, no markers, markers but no corners, too few
        corners, or corners on one line (a pose or calibration needs a 2-D spread).
    """
    problem = exposure_problem(image)
    if problem:
        raise CalibrationError(f"{name}: {problem}")
    gray = to_gray8(image)
    corners, ids, _, marker_ids = _detector(spec).detectBoard(gray)
    n_markers = 0 if marker_ids is None else len(marker_ids)
    n = 0 if ids is None else len(ids)
    board_text = f"{spec.squares_x}x{spec.squares_y} {spec.dictionary}{' legacy' if spec.legacy else ''} board"
    if n_markers == 0:
        raise CalibrationError(f"{name}: board not found: no {spec.dictionary} markers detected "
                               "(is the board in view, in focus, and printed from this dictionary?)")
    if n == 0:
        raise CalibrationError(f"{name}: {n_markers} markers found but no ChArUco corners of a {board_text}: "
                               "check the board size and the legacy flag "
                               "(boards from OpenCV < 4.6 or calib.io need --legacy)")
    if n < min_corners:
        raise CalibrationError(f"{name}: only {n} ChArUco corners found (expected >= {min_corners})")
    obj, img = spec.board().matchImagePoints(corners, ids)
    obj = np.asarray(obj, dtype=float).reshape(-1, 3)
    img = np.asarray(img, dtype=float).reshape(-1, 2)
    spread = np.linalg.svd(obj[:, :2] - obj[:, :2].mean(axis=0), compute_uv=False)
    if spread[1] / np.sqrt(len(obj)) < COLLINEAR_FRACTION * spec.square_m:
        raise CalibrationError(f"{name}: the {n} corners found lie on one line "
                               "(expected corners spread over the board)")
    h, w = gray.shape
    log.debug("%s: %d markers, %d corners", name, n_markers, n)
    return Detection(name, (int(w), int(h)), np.asarray(ids).ravel().astype(int), img, obj, n_markers)

