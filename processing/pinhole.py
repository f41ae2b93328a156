"""The pinhole camera with OpenCV's lens model: the one copy that the calibration (which
estimates it) and the simulator (which renders through it) share.

Conventions are OpenCV's, so that results compare with ``cv2.calibrateCamera``,
``cv2.solvePnP`` and ``cv2.projectPoints`` directly: camera axes x right, y down, z forward;
integer pixel coordinates (u, v) = (column, row) are pixel centres; the camera matrix is
K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew).

Distortion maps normalized undistorted coordinates (x, y) = (X/Z, Y/Z) to distorted ones,
with (k1, k2, p1, p2[, k3]) and r² = x² + y²:

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y

:func:`apply_distortion` evaluates it; :func:`invert_distortion` undoes it by Newton's method
with the analytic Jacobian (converged to 1e-12 rather than ``cv2.undistortPoints``' five
fixed-point steps, which leave ~0.01 px at the image corners of a strongly distorted lens);
:func:`pixel_to_normalized` takes pixels through K⁻¹ and the inverse; :func:`normalized_to_rays`
makes unit ray directions of the result.

Pure numpy; nothing here needs OpenCV.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

#: Newton iterations at most for the lens inverse (quadratic convergence: 3–5 suffice for any
#: lens whose distortion is invertible over the image).
_UNDISTORT_ITERATIONS = 20
#: Residual of the distortion equations (normalized image units) above which the lens is
#: called not invertible there; 1e-12 is ~1e-9 px at f = 1000 px.
_UNDISTORT_TOLERANCE = 1e-12
#: Residual below which Newton's method has converged to round-off and stops early.
_UNDISTORT_CONVERGED = 1e-15
#: Rays with a component along the sample normal below this (unit direction) run parallel to
#: the sample plane: they never meet it within any distance that matters (1e-12 m camera
#: height → 1 m miss distance).
PARALLEL_EPS = 1e-12


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The camera matrix K (3, 3) of focal lengths and principal point, px."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """Focal lengths, principal point and image size in pixels (OpenCV: integer coordinates
    are pixel centres) — what a camera calibration estimates and the simulator renders with;
    their classes add the lens distortion.

    Parameters
    ----------
    fx, fy : float
        Focal lengths, px.
    cx, cy : float
        Principal point, px.
    width, height : int
        Image size, px.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def matrix(self) -> np.ndarray:
        """The camera matrix K (3, 3)."""
        return camera_matrix(self.fx, self.fy, self.cx, self.cy)


def _coefficients(dist_coeffs: npt.ArrayLike) -> tuple[np.ndarray, float, float, float, float, float]:
    d = np.asarray(dist_coeffs, dtype=float).ravel()
    if d.size not in (4, 5) or not np.all(np.isfinite(d)):
        raise ValueError(f"distortion must be 4 or 5 finite coefficients (k1, k2, p1, p2[, k3]), got {d.tolist()}")
    k3 = d[4] if d.size == 5 else 0.0
    return d, d[0], d[1], d[2], d[3], k3


def apply_distortion(x: npt.ArrayLike, y: npt.ArrayLike, dist_coeffs: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Distorted normalized coordinates (x_d, y_d) of undistorted ones (any shape), OpenCV's
    model (see the module notes; ``dist_coeffs`` (k1, k2, p1, p2[, k3]))."""
    _, k1, k2, p1, p2, k3 = _coefficients(dist_coeffs)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y


def invert_distortion(xd: npt.ArrayLike, yd: npt.ArrayLike,
                      dist_coeffs: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalized coordinates (x, y) of distorted ones (x_d, y_d) (any shape):
    the inverse of :func:`apply_distortion` by Newton's method with the analytic Jacobian.

    Raises
    ------
    ValueError
        Other than 4 or 5 finite coefficients, or a lens that folds over (no unique inverse)
        at some of the points.
    """
    d, k1, k2, p1, p2, k3 = _coefficients(dist_coeffs)
    xd = np.asarray(xd, dtype=float)
    yd = np.asarray(yd, dtype=float)
    x, y = xd.copy(), yd.copy()
    if not np.any(d):
        return x, y
    scale = np.maximum(1.0, np.hypot(xd, yd))
    for _ in range(_UNDISTORT_ITERATIONS):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        g = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r²
        fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        a = radial + 2 * x * x * g + 2 * p1 * y + 6 * p2 * x
        b = 2 * x * y * g + 2 * p1 * x + 2 * p2 * y
        c = radial + 2 * y * y * g + 6 * p1 * y + 2 * p2 * x
        det = a * c - b * b
        if np.any(det <= 0):
            raise ValueError(f"distortion {d.tolist()} folds over inside the image "
                             "(Jacobian determinant <= 0): no inverse")
        if not np.any(np.abs(fx) + np.abs(fy) > _UNDISTORT_CONVERGED * scale):
            break
        x = x - (c * fx - b * fy) / det
        y = y - (a * fy - b * fx) / det
    xr, yr = apply_distortion(x, y, d)
    res = np.hypot(xr - xd, yr - yd)
    if np.any(res > _UNDISTORT_TOLERANCE * scale):
        raise ValueError(f"distortion {d.tolist()} could not be inverted inside the image (residual {res.max():.3g})")
    return x, y


def pixel_to_normalized(u_px: npt.ArrayLike, v_px: npt.ArrayLike, camera_matrix: npt.ArrayLike,
                        dist_coeffs: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Normalized undistorted coordinates (x, y) = (X/Z, Y/Z) of pixel positions (any shape).

    Parameters
    ----------
    u_px, v_px : array
        Pixel coordinates (column, row), px; integer values are pixel centres.
    camera_matrix : array (3, 3)
        K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px.
    dist_coeffs : array (4,) or (5,)
        (k1, k2, p1, p2[, k3]).

    Raises
    ------
    ValueError
        A skewed K, other distortion models, or a lens that folds over (no unique inverse)
        at some pixel.
    """
    k = np.asarray(camera_matrix, dtype=float)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f"camera matrix must be a finite (3, 3) K with fx, fy > 0, got {k.tolist()}")
    _coefficients(dist_coeffs)
    if k[0, 1] != 0 or np.any(k[1:, 0] != 0) or k[2, 1] != 0 or k[2, 2] != 1:
        raise ValueError(f"camera matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (OpenCV's projection has no "
                         f"skew), got {k.tolist()}")
    xd = (np.asarray(u_px, dtype=float) - k[0, 2]) / k[0, 0]
    yd = (np.asarray(v_px, dtype=float) - k[1, 2]) / k[1, 1]
    return invert_distortion(xd, yd, dist_coeffs)


def normalized_to_rays(x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
    """Unit ray directions (..., 3), camera frame, through normalized coordinates (x, y)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    inv = 1.0 / np.sqrt(x * x + y * y + 1.0)
    return np.stack([x * inv, y * inv, inv], axis=-1)
