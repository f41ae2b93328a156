"""Camera intrinsics and lens distortion from ChArUco views (Zhang 2000, as ``cv2.calibrateCamera``).

Pipeline: every image is checked (blank, saturated) and searched for the board
(:func:`calibration.board.detect`); views that fail are rejected with their reason. The rest
go to ``cv2.calibrateCameraExtended``; while the worst view's RMS reprojection error exceeds
``reject_factor`` × the median (and ``reject_floor_px``), that view is rejected and the
calibration repeated — one view at a time, because one bad view inflates every other view's
error too.

Degenerate sets are refused rather than solved: fewer than ``min_views`` usable views; views
that all show the board square-on (no perspective: the focal length is then unobservable and
OpenCV returns a confident garbage value, e.g. 4200 px for a 610 px lens); and views whose
board planes are all parallel (Zhang 2000, §3.3: a view parallel to an earlier one adds no
constraint), measured as the largest angle between the board normals in the camera frame.

Distortion models (``model``): ``"radial2"`` k1, k2 (``CALIB_ZERO_TANGENT_DIST |
CALIB_FIX_K3``; the default, and exactly the simulator's lens, :class:`simulator.render.Intrinsics`),
``"radial3"`` adds k3, ``"brown"`` frees k1, k2, p1, p2, k3. Coefficients are always stored as
OpenCV's five (k1, k2, p1, p2, k3); K and the lens model are :mod:`processing.pinhole`'s.

Reference: Z. Zhang, "A flexible new technique for camera calibration", IEEE PAMI 22(11), 2000.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from drivers.config import ConfigError, Table
from processing.pinhole import PinholeCamera

from .board import BoardSpec, Detection, board_from_table, detect, load_image
from .files import CalibrationError, CalibrationFile, read_calibration, write_calibration

log = logging.getLogger(__name__)

MODELS = ("radial2", "radial3", "brown")
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
#: A view is "square-on" when the perspective of its board homography changes the
#: homogeneous scale by less than this across the board (≈ 1° of tilt for a board that
#: spans half the field of view); a set of only such views cannot fix the focal length.
MIN_PERSPECTIVE = 0.01


def _flags(model: str) -> int:
    import cv2

    if model == "radial2":
        return cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
    if model == "radial3":
        return cv2.CALIB_ZERO_TANGENT_DIST
    if model == "brown":
        return 0
    raise ValueError(f"camera calibration: model {model!r} must be one of {', '.join(MODELS)}")


@dataclass(frozen=True)
class ViewResult:
    """One view used in the calibration: its corner count, RMS reprojection error [px] and
    the board's tilt from square-on [deg]."""

    name: str
    corners: int
    error_px: float
    tilt_deg: float


@dataclass(frozen=True, eq=False)
class CameraCalibration(PinholeCamera):
    """Pinhole intrinsics and distortion (OpenCV conventions: integer pixel coordinates are
    pixel centres; x_d = x(1 + k1 r² + k2 r⁴ + k3 r⁶) + tangential terms).

    Attributes
    ----------
    fx, fy, cx, cy, width, height
        As :class:`~processing.pinhole.PinholeCamera`: focal lengths, principal point and
        image size, px.
    dist : array (5,)
        (k1, k2, p1, p2, k3).
    model : str
        Which coefficients were free (:data:`MODELS`).
    rms_px : float
        RMS reprojection error over every corner of the views used, px.
    views : tuple of ViewResult
    rejected : tuple of (name, reason)
    std : dict
        One-sigma uncertainties from OpenCV (fx, fy, cx, cy [px], k1 … k3).
    normal_spread_deg : float
        Largest angle between two views' board normals, deg.
    board : BoardSpec or None
    id : str or None
        The calibration file's id once saved or loaded.
    """

    dist: np.ndarray
    model: str = "radial2"
    rms_px: float = float("nan")
    views: tuple[ViewResult, ...] = ()
    rejected: tuple[tuple[str, str], ...] = ()
    std: dict[str, float] = field(default_factory=dict)
    normal_spread_deg: float = float("nan")
    board: BoardSpec | None = None
    id: str | None = None

    def to_body(self) -> dict[str, Any]:
        body: dict[str, Any] = {
            "fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy),
            "width": int(self.width), "height": int(self.height),
            "distortion": [float(v) for v in self.dist], "distortion_names": ["k1", "k2", "p1", "p2", "k3"],
            "model": self.model, "rms_px": float(self.rms_px), "normal_spread_deg": float(self.normal_spread_deg),
            "conventions": "OpenCV: integer pixel coordinates are pixel centres; x_c = R X + t",
            "std": {k: float(v) for k, v in self.std.items()},
        }
        if self.board is not None:
            body["board"] = self.board.to_body()
        body["views"] = [{"name": v.name, "corners": v.corners, "error_px": v.error_px, "tilt_deg": v.tilt_deg}
                         for v in self.views]
        body["rejected"] = [{"name": n, "reason": r} for n, r in self.rejected]
        return body

    @classmethod
    def from_file(cls, cal: CalibrationFile) -> "CameraCalibration":
        t = Table(cal.body, cal.path or "<camera>", "camera")
        k = {key: t.get(key, float, check=lambda v: None if v > 0 else "must be > 0") for key in ("fx", "fy")}
        k.update({key: t.get(key, float) for key in ("cx", "cy")})
        size = {key: t.get(key, int, check=lambda v: None if v >= 1 else "must be >= 1 px")
                for key in ("width", "height")}
        dist = t.get("distortion", list, check=lambda v: None if len(v) == 5 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)
            else "expected 5 finite numbers (k1, k2, p1, p2, k3)")
        t.get("distortion_names", list)
        model = t.get("model", str, choices=MODELS)
        rms = t.get("rms_px", float)
        spread = t.get("normal_spread_deg", float)
        t.get("conventions", str)
        std = {key: float(v) for key, v in t.get("std", dict).items()}
        board = board_from_table(t.table("board")) if t.has("board") else None
        views = tuple(ViewResult(str(v["name"]), int(v["corners"]), float(v["error_px"]), float(v["tilt_deg"]))
                      for v in t.get("views", list))
        rejected = tuple((str(r["name"]), str(r["reason"])) for r in t.get("rejected", list))
        t.finish()
        return cls(k["fx"], k["fy"], k["cx"], k["cy"], size["width"], size["height"],
                   np.array(dist, dtype=float), model, rms, views, rejected, std, spread, board, cal.id)


def save_camera(cal: CameraCalibration, out: str | Path | None = None) -> CalibrationFile:
    """Write the calibration (see :func:`calibration.files.write_calibration` for ``out``)."""
    return write_calibration("camera", cal.to_body(), out)


def load_camera(path: str | Path) -> CameraCalibration:
    """Read a ``camera`` calibration file (validated; errors name the file and key)."""
    try:
        return CameraCalibration.from_file(read_calibration(path, "camera"))
    except (KeyError, TypeError) as exc:  # a malformed views/rejected entry
        raise ConfigError(path, "camera", f"malformed entry ({exc})") from None


def perspective(detection: Detection) -> float:
    """How far from square-on a view is, without knowing the camera: the relative change of
    the homogeneous scale w = h₃·(X, Y, 1) of the board→image homography across the
    corners (0 for a board parallel to the image plane; ≈ extent·sin(tilt)/distance)."""
    import cv2

    h, _ = cv2.findHomography(detection.object_m[:, :2], detection.corners_px, 0)
    if h is None:
        return 0.0
    w = detection.object_m[:, :2] @ h[2, :2] + h[2, 2]
    return float((w.max() - w.min()) / np.abs(w).mean())


def calibrate(detections: Sequence[Detection], *, model: str = "radial2", reject_factor: float = 3.0,
              reject_floor_px: float = 0.25, min_views: int = 4, min_normal_spread_deg: float = 10.0,
              rejected: Iterable[tuple[str, str]] = (), board: BoardSpec | None = None) -> CameraCalibration:
    """Calibrate from detected views, rejecting bad ones (see the module notes).

    Parameters
    ----------
    detections : sequence of Detection
        All of one camera at one image size.
    model : {"radial2", "radial3", "brown"}
        Free distortion coefficients.
    reject_factor : float
        A view is rejected when its RMS error exceeds this × the median view error …
    reject_floor_px : float
        … and this many px (a view at 0.2 px among views at 0.05 px is still good).
    min_views : int
        Usable views required (>= 3).
    min_normal_spread_deg : float
        Required largest angle between two board normals, deg.
    rejected : iterable of (name, reason)
        Views already rejected (e.g. board not found), for the record and the messages.

    Raises
    ------
    CalibrationError
        Too few views, all square-on, all parallel, or OpenCV failing; the message lists the
        rejected views and why.
    """
    import cv2

    flags = _flags(model)
    if min_views < 3:
        raise ValueError(f"camera calibration: min_views {min_views!r} must be >= 3")
    rejected = list(rejected)
    active = list(detections)
    sizes = {d.image_size for d in active}
    if len(sizes) > 1:
        first = active[0]
        odd = next(d for d in active if d.image_size != first.image_size)
        raise CalibrationError(f"{odd.name}: image size {odd.image_size[0]}x{odd.image_size[1]} differs from "
                               f"{first.name}'s {first.image_size[0]}x{first.image_size[1]} (one camera, one size)")

    def too_few() -> CalibrationError:
        why = "; ".join(f"{n}: {r}" for n, r in rejected) or "no views given"
        return CalibrationError(f"camera calibration: {len(active)} usable view(s), expected >= {min_views} "
                                f"(rejected: {why})")

    while True:
        if len(active) < min_views:
            raise too_few()
        persp = np.array([perspective(d) for d in active])
        if persp.max() < MIN_PERSPECTIVE:
            raise CalibrationError(f"camera calibration: all {len(active)} views show the board square-on (perspective "
                                   f"<= {persp.max():.4f}, expected some >= {MIN_PERSPECTIVE}): "
                                   "the focal length cannot be determined; "
                                   "tilt the board by 20-45° in different directions between views")
        size = active[0].image_size
        objs = [d.object_m.astype(np.float32).reshape(-1, 1, 3) for d in active]
        imgs = [d.corners_px.astype(np.float32).reshape(-1, 1, 2) for d in active]
        try:
            # None for the camera matrix and distortion: start from scratch (OpenCV's stubs only allow arrays there)
            rms, k, dist, rvecs, _, std, _, errors = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
                objs, imgs, size, None, None, flags=flags)
        except cv2.error as exc:
            raise CalibrationError(f"camera calibration: OpenCV failed on {len(active)} views "
                                   f"({str(exc).strip().splitlines()[-1]})") from None
        errors = np.asarray(errors, dtype=float).ravel()
        if not (np.isfinite(rms) and np.all(np.isfinite(k)) and np.all(np.isfinite(dist))):
            raise CalibrationError(f"camera calibration: no finite solution from {len(active)} views")
        median = float(np.median(errors))
        worst = int(np.argmax(errors))
        if errors[worst] > reject_factor * median and errors[worst] > reject_floor_px:
            reason = (f"reprojection error {errors[worst]:.3f} px > {reject_factor:g} x the median {median:.3f} px")
            log.info("camera calibration: rejecting %s: %s", active[worst].name, reason)
            rejected.append((active[worst].name, reason))
            del active[worst]
            continue
        break

    normals = np.array([cv2.Rodrigues(r)[0][:, 2] for r in rvecs])
    cos = np.clip(np.abs(normals @ normals.T), 0.0, 1.0)
    spread = float(np.degrees(np.arccos(cos.min())))
    if spread < min_normal_spread_deg:
        raise CalibrationError(f"camera calibration: the board planes of all {len(active)} views are parallel within "
                               f"{spread:.1f}° (expected >= {min_normal_spread_deg:g}°): "
                               "parallel views do not determine the intrinsics (Zhang 2000); "
                               "tilt the board in different directions between views")
    tilts = np.degrees(np.arccos(np.clip(np.abs(normals[:, 2]), 0.0, 1.0)))
    views = tuple(ViewResult(d.name, len(d.ids), float(e), float(t)) for d, e, t in zip(active, errors, tilts))
    dist5 = np.zeros(5)
    dist5[: min(5, dist.size)] = dist.ravel()[:5]
    std = dict(zip(_STD_NAMES, (float(v) for v in np.asarray(std).ravel()[: len(_STD_NAMES)])))
    cal = CameraCalibration(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), int(size[0]), int(size[1]),
                            dist5, model, float(rms), views, tuple(rejected), std, spread, board)
    log.info("camera calibration: %d views, rms %.3f px, fx %.2f fy %.2f cx %.2f cy %.2f px, %d rejected",
             len(views), cal.rms_px, cal.fx, cal.fy, cal.cx, cal.cy, len(rejected))
    return cal


def calibrate_images(images: Sequence[str | Path | tuple[str, np.ndarray]], board: BoardSpec,
                     **kwargs) -> CameraCalibration:
    """:func:`calibrate` from image files (or (name, array) pairs): each is read, checked and
    searched for the board; an image that fails is rejected with its reason, not fatal."""
    detections, rejected = [], []
    for item in images:
        name = item[0] if isinstance(item, tuple) else str(item)
        try:
            image = item[1] if isinstance(item, tuple) else load_image(item)
            detections.append(detect(image, board, name))
        except CalibrationError as exc:
            reason = str(exc).removeprefix(f"{name}: ")
            log.info("camera calibration: rejecting %s: %s", name, reason)
            rejected.append((name, reason))
    return calibrate(detections, rejected=rejected, board=board, **kwargs)
