"""The sample's pose relative to the camera, from a ChArUco board lying on the sample holder,
and the per-pixel directions ωi, ωo that processing needs.

Sample frame and board frame are :mod:`processing.charuco`'s (the board centred on the sample,
normal +z out of the board, x along the board's x; :func:`board_to_sample`), the same as the
simulator renders. The board stands in for the sample: its printed face must be where the
sample's surface will be.

Camera pose: x_c = R (X_s − C), R (3, 3) sample → camera, C the camera centre in the sample
frame [m] (OpenCV's x right, y down, z forward).

:func:`pixel_geometry` takes plain arrays (K, distortion, R, C, light position) so that
processing can call it without this package's types; its lens inverse is
:func:`processing.pinhole.pixel_to_normalized` (pure numpy, Newton's method on OpenCV's
distortion model).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from drivers.config import Table
from processing.charuco import board_to_sample, camera_in_sample  # noqa: F401 (board_to_sample: re-exported)
from processing.pinhole import PARALLEL_EPS, normalized_to_rays, pixel_to_normalized

from .board import BoardSpec, Detection, board_from_table, detect, load_image
from .camera import CameraCalibration
from .files import CalibrationError, CalibrationFile, read_calibration, write_calibration

log = logging.getLogger(__name__)

#: RMS reprojection error [px] above which a board pose is refused: the camera calibration
#: or the board spec does not belong to this image.
MAX_POSE_RMS_PX = 2.0


@dataclass(frozen=True, eq=False)
class SamplePose:
    """The camera's pose in the sample frame, found from one view of the board.

    Attributes
    ----------
    rotation : array (3, 3)
        R, sample frame → camera frame.
    position_m : array (3,)
        Camera centre C in the sample frame, m.
    board_rvec, board_tvec_m : array (3,)
        OpenCV's pose of the board in the camera frame (x_c = R(rvec) X_b + tvec), rad and m.
    rms_px : float
        RMS reprojection error of the corners, px.
    corners : int
    image_size : (int, int)
        (width, height), px.
    camera_id : str or None
        Id of the camera calibration used.
    board : BoardSpec
    id : str or None
    """

    rotation: np.ndarray
    position_m: np.ndarray
    board_rvec: np.ndarray
    board_tvec_m: np.ndarray
    rms_px: float
    corners: int
    image_size: tuple[int, int]
    camera_id: str | None
    board: BoardSpec
    id: str | None = None
    #: (φo, θo) of the detector arm when the image was taken, deg: the nominal camera pose
    #: the measured one is compared with (:meth:`mount`), in the sample's frame (on a
    #: rotating-sample rig φo = detector_azimuth − sample_rotation), reached with a positive
    #: zenith joint; on the normal φo is the arm's azimuth, which sets the camera's roll
    #: (docs/conventions.md). Default: the camera on the normal, the arm at azimuth 0.
    detector_deg: tuple[float, float] = (0.0, 0.0)

    def to_body(self) -> dict[str, Any]:
        return {
            "camera_id": self.camera_id or "", "image_width": int(self.image_size[0]),
            "image_height": int(self.image_size[1]),
            "rotation": [[float(v) for v in row] for row in self.rotation],
            "camera_position_m": [float(v) for v in self.position_m],
            "board_rvec": [float(v) for v in self.board_rvec], "board_tvec_m": [float(v) for v in self.board_tvec_m],
            "rms_px": float(self.rms_px), "corners": int(self.corners),
            "conventions": "x_c = R (X_s - C); sample frame: board centre, +z out of the board, x along board x",
            "detector_phi_deg": float(self.detector_deg[0]), "detector_theta_deg": float(self.detector_deg[1]),
            "board": self.board.to_body(),
        }

    @classmethod
    def from_file(cls, cal: CalibrationFile) -> "SamplePose":
        t = Table(cal.body, cal.path or "<pose>", "pose")
        camera_id = t.get("camera_id", str)
        size = (t.get("image_width", int), t.get("image_height", int))
        rot = np.array(t.get("rotation", list,
                             check=lambda v: None if np.shape(v) == (3, 3) else "expected 3 rows of 3 numbers"),
                       dtype=float)
        vec = lambda v: None if np.shape(v) == (3,) else "expected 3 numbers"  # noqa: E731
        c = np.array(t.get("camera_position_m", list, check=vec), dtype=float)
        rvec = np.array(t.get("board_rvec", list, check=vec), dtype=float)
        tvec = np.array(t.get("board_tvec_m", list, check=vec), dtype=float)
        rms = t.get("rms_px", float)
        corners = t.get("corners", int)
        t.get("conventions", str)
        detector = (t.get("detector_phi_deg", float, 0.0),
                    t.get("detector_theta_deg", float, 0.0,
                          check=lambda v: None if 0 <= v < 90 else "expected [0, 90) deg"))
        board = board_from_table(t.table("board"))
        t.finish()
        if np.abs(rot @ rot.T - np.eye(3)).max() > 1e-9 or np.linalg.det(rot) < 0:
            raise t.error("rotation", "is not a proper rotation matrix")
        return cls(rot, c, rvec, tvec, rms, corners, size, camera_id or None, board, cal.id, detector)

    def mount(self, nominal_rotation, nominal_position_m) -> "SampleMount":
        """The sample frame's pose in the nominal (instrument) frame, from this pose and the
        nominal camera pose at :attr:`detector_deg` (x_c = R_n (X_n − C_n), e.g. the rig's
        camera aimed at the origin from the detector arm).

        x_c = R_n (X_n − C_n) = R (X_s − C) for every point gives X_n = Q X_s + t with
        Q = R_nᵀ R and t = C_n − Q C.
        """
        r_n = np.asarray(nominal_rotation, dtype=float)
        q = r_n.T @ self.rotation
        return SampleMount(q, np.asarray(nominal_position_m, dtype=float) - q @ self.position_m)

    def pixel_geometry(self, camera: CameraCalibration, light_position_m, **kwargs) -> "PixelGeometry":
        """:func:`pixel_geometry` for this pose and ``camera``."""
        if (camera.width, camera.height) != tuple(self.image_size):
            raise ValueError(f"pose {self.id}: found on {self.image_size[0]}x{self.image_size[1]} images, camera "
                             f"{camera.id} is {camera.width}x{camera.height}")
        return pixel_geometry(camera.matrix, camera.dist, self.rotation, self.position_m, light_position_m,
                              camera.width, camera.height, **kwargs)


def save_pose(pose: SamplePose, out: str | Path | None = None) -> CalibrationFile:
    return write_calibration("pose", pose.to_body(), out)


def load_pose(path: str | Path) -> SamplePose:
    return SamplePose.from_file(read_calibration(path, "pose"))


def estimate_pose(detection: Detection, camera: CameraCalibration, board: BoardSpec, *,
                  max_rms_px: float = MAX_POSE_RMS_PX) -> SamplePose:
    """The board's (= sample's) pose from one view: ``solvePnP`` (IPPE for a plane, then
    Levenberg–Marquardt refinement) on the ChArUco corners with the camera's intrinsics.

    Raises
    ------
    CalibrationError
        The image size does not match the camera calibration, the fit is poor (> max_rms_px),
        or the camera is not above the sample.
    """
    import cv2

    w, h = detection.image_size
    if (w, h) != (camera.width, camera.height):
        raise CalibrationError(f"{detection.name}: image is {w}x{h} px but camera calibration {camera.id or ''} is for "
                               f"{camera.width}x{camera.height} px")
    obj = detection.object_m.astype(np.float64).reshape(-1, 1, 3)
    img = detection.corners_px.astype(np.float64).reshape(-1, 1, 2)
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.matrix, camera.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError(f"{detection.name}: solvePnP found no board pose from {len(obj)} corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.matrix, camera.dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.matrix, camera.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
    if not rms <= max_rms_px:
        raise CalibrationError(f"{detection.name}: the board pose reprojects with {rms:.2f} px RMS (expected <= "
                               f"{max_rms_px:g} px): wrong camera calibration or board spec for this image?")
    r_cb = cv2.Rodrigues(rvec)[0]
    t_cb = tvec.reshape(3)
    rotation, position = camera_in_sample(board, r_cb, t_cb)
    if not position[2] > 0:
        raise CalibrationError(f"{detection.name}: the camera comes out {position[2]:.3f} m below the board plane "
                               "(expected above it): is the board upside down or the legacy flag wrong?")
    log.info("%s: camera at %s m in the sample frame, %d corners, rms %.3f px", detection.name,
             np.round(position, 4).tolist(), len(obj), rms)
    return SamplePose(rotation, position, rvec.reshape(3), t_cb, rms, len(obj), (w, h), camera.id, board)


def pose_from_image(path: str | Path, camera: CameraCalibration, board: BoardSpec) -> SamplePose:
    """:func:`estimate_pose` on an image file."""
    return estimate_pose(detect(load_image(path), board, str(path)), camera, board)


class SampleMount(NamedTuple):
    """Where the sample sits in the nominal frame: X_nominal = rotation · X_sample + translation_m
    (identity and zero for a sample exactly where the rig's geometry puts it)."""

    rotation: np.ndarray  #: Q (3, 3), sample frame → nominal frame
    translation_m: np.ndarray  #: t (3,), m

    def point(self, x_nominal_m) -> np.ndarray:
        """A nominal-frame point (a light, a camera centre) in the sample frame: Qᵀ (X − t)."""
        return (np.asarray(x_nominal_m, dtype=float) - self.translation_m) @ self.rotation

    def camera(self, nominal_rotation, nominal_position_m) -> tuple[np.ndarray, np.ndarray]:
        """(R, C) in the sample frame of a camera whose nominal pose is (R_n, C_n): R = R_n Q."""
        return np.asarray(nominal_rotation, dtype=float) @ self.rotation, self.point(nominal_position_m)

    def tilt_deg(self) -> float:
        """Angle between the sample's normal and the nominal one, deg."""
        return float(np.degrees(np.arccos(np.clip(self.rotation[2, 2], -1.0, 1.0))))


class PixelGeometry(NamedTuple):
    """Per-pixel geometry, sample frame. ``wi``/``wo``/``point_m`` are NaN where ``mask`` is False."""

    wi: np.ndarray  #: (..., 3) unit vectors towards the light
    wo: np.ndarray  #: (..., 3) unit vectors towards the camera
    point_m: np.ndarray  #: (..., 3) where the pixel's ray meets the sample plane z = 0, m
    mask: np.ndarray  #: (...) bool: the ray meets the plane (inside the sample, if a size was given)


def pixel_geometry(camera_matrix, dist_coeffs, rotation, position_m, light_position_m, width: int | None = None,
                   height: int | None = None, *, u_px=None, v_px=None,
                   sample_size_m: float | None = None) -> PixelGeometry:
    """Per-pixel ωi and ωo (unit vectors, sample frame) for a camera and a point light.

    Each pixel's ray (through the pixel centre, lens distortion undone) meets the sample
    plane z = 0 at P; ωo = (C − P)/|C − P| (= minus the ray direction) and
    ωi = (L − P)/|L − P| from the finite distances, so every pixel has its own pair.

    Parameters
    ----------
    camera_matrix : array (3, 3)
        K, px.
    dist_coeffs : array (4,) or (5,)
        OpenCV's (k1, k2, p1, p2[, k3]).
    rotation : array (3, 3)
        R, sample → camera (x_c = R (X − C)).
    position_m : array (3,)
        Camera centre C in the sample frame, m (above the sample: C_z > 0).
    light_position_m : array (3,)
        Point light L in the sample frame, m.
    width, height : int, optional
        Image size, px: every pixel, results shaped (height, width, 3).
    u_px, v_px : array, optional
        Instead: pixel coordinates (column, row) of any shape.
    sample_size_m : float, optional
        Side of a square sample centred at the origin; pixels outside it are masked.

    Returns
    -------
    PixelGeometry
    """
    r = np.asarray(rotation, dtype=float)
    c = np.asarray(position_m, dtype=float).reshape(-1)
    lp = np.asarray(light_position_m, dtype=float).reshape(-1)
    if r.shape != (3, 3) or np.abs(r @ r.T - np.eye(3)).max() > 1e-9 or np.linalg.det(r) < 0:
        raise ValueError("pixel_geometry: rotation must be a proper rotation matrix (3, 3)")
    if c.shape != (3,) or lp.shape != (3,) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(lp))):
        raise ValueError("pixel_geometry: position_m and light_position_m must be finite 3-vectors, "
                         f"got {c.tolist()} and {lp.tolist()}")
    if not c[2] > 0:
        raise ValueError("pixel_geometry: the camera must be above the sample plane (C_z > 0 m), "
                         f"got C = {c.tolist()} m")
    if u_px is None:
        if width is None or height is None:
            raise ValueError("pixel_geometry: give width and height, or u_px and v_px")
        v_px, u_px = np.mgrid[0:height, 0:width].astype(float)
    u_px, v_px = np.broadcast_arrays(np.asarray(u_px, dtype=float), np.asarray(v_px, dtype=float))
    ray_c = normalized_to_rays(*pixel_to_normalized(u_px, v_px, camera_matrix, dist_coeffs))
    ray = ray_c @ r  # Rᵀ d per pixel: camera → sample frame
    down = ray[..., 2] < -PARALLEL_EPS
    t = -c[2] / np.where(down, ray[..., 2], -1.0)
    p = c + t[..., None] * ray
    mask = down
    if sample_size_m is not None:
        mask = mask & (np.abs(p[..., 0]) <= sample_size_m / 2) & (np.abs(p[..., 1]) <= sample_size_m / 2)
    p[..., 2] = 0.0  # on the plane exactly: c + t·d leaves ~1e-17 m of round-off
    to_light = lp - p
    dist = np.linalg.norm(to_light, axis=-1, keepdims=True)
    lit = mask & (dist[..., 0] > 0)
    wi = np.where(lit[..., None], to_light / np.where(dist > 0, dist, 1.0), np.nan)
    wo = np.where(mask[..., None], -ray, np.nan)
    return PixelGeometry(wi, wo, np.where(mask[..., None], p, np.nan), mask)
