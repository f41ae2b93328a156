"""ChArUco board render mode: the sample is a printed calibration board.

The board (``cv2.aruco.CharucoBoard``) is the sample's albedo texture on a Lambertian
reflector, lit by a point light and seen through :func:`simulator.render.render_sample`, so
calibration code sees the same pinhole/distortion conventions as the BRDF simulation. The
ground truth returned is what ``cv2.calibrateCamera`` estimates: the intrinsics and the
board's pose in the camera frame (rvec, tvec).

The board's specification, its ``cv2.aruco.CharucoBoard``, its frame and where it lies on the
sample (:func:`processing.charuco.board_to_sample`: centred, board x along sample +x, board
z along sample −z) are :mod:`processing.charuco`'s — the very code the calibration uses to
find it; :class:`CharucoSpec` adds the white paper around the board.

OpenCV is imported when a board is made, not when this module is imported.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from processing.charuco import BoardSpec, board_in_camera, board_to_sample
from processing.models import Lambert

from .render import CameraPose, Intrinsics, PointLight, look_at, render_sample
from .sensor import noise_rng

log = logging.getLogger(__name__)

#: Albedo of the printed black and of the white paper (matte laser print on paper).
BLACK_ALBEDO = 0.04
WHITE_ALBEDO = 0.85


@dataclass(frozen=True)
class CharucoSpec(BoardSpec):
    """A ChArUco board printed on a square sample: a :class:`~processing.charuco.BoardSpec`
    (with a default board) and the white paper around it.

    Parameters
    ----------
    squares_x, squares_y, square_m, marker_m, dictionary, legacy
        As :class:`~processing.charuco.BoardSpec`; default 7 × 5 squares of 30 mm with
        22 mm markers from ``DICT_5X5_100``.
    margin_m : float
        White paper around the board, m (the sample is the board plus this margin).
    """

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.03
    marker_m: float = 0.022
    margin_m: float = 0.01

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.margin_m >= 0:
            raise ValueError(f"charuco: margin_m must be >= 0 m, got {self.margin_m!r}")

    @property
    def sample_size_m(self) -> float:
        """Side of the square sample that holds the board and its margin, m."""
        return max(self.width_m, self.height_m) + 2 * self.margin_m


class BoardTexture:
    """Albedo of the board at sample-plane points: the board bitmap looked up nearest-texel.

    Parameters
    ----------
    spec : CharucoSpec
    px_per_square : int
        Resolution of the bitmap; texels should be smaller than a sub-pixel sample.
    """

    def __init__(self, spec: CharucoSpec, px_per_square: int = 120):
        self.spec = spec
        self.px_per_m = px_per_square / spec.square_m
        size = (spec.squares_x * px_per_square, spec.squares_y * px_per_square)
        bitmap = spec.board().generateImage(size, marginSize=0, borderBits=1)
        self.albedo = np.where(bitmap > 127, WHITE_ALBEDO, BLACK_ALBEDO)

    def __call__(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        # board coordinates of the sample point: X_b = R_sb (X_s − t_sb), R_sb diagonal
        r_sb, t_sb = board_to_sample(self.spec)
        col = np.floor((x_m - t_sb[0]) * r_sb[0, 0] * self.px_per_m).astype(np.int64)
        row = np.floor((y_m - t_sb[1]) * r_sb[1, 1] * self.px_per_m).astype(np.int64)
        h, w = self.albedo.shape
        on = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        return np.where(on, self.albedo[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], WHITE_ALBEDO)


@dataclass(frozen=True, eq=False)
class CharucoView:
    """A rendered view and its ground truth.

    Attributes
    ----------
    image : array (H, W) uint8
        Grey image, white paper at the sample centre at ``white_dn``.
    intrinsics : Intrinsics
    pose : CameraPose
        Camera pose in the sample frame.
    rvec, tvec : array (3,)
        The board's pose in the camera frame (OpenCV), x_c = R(rvec) X_board + tvec, m.
    spec : CharucoSpec
    """

    image: np.ndarray
    intrinsics: Intrinsics
    pose: CameraPose
    rvec: np.ndarray
    tvec: np.ndarray
    spec: CharucoSpec

    def corners_px(self) -> np.ndarray:
        """Ground-truth image positions (N, 2) of the board's chessboard corners, in
        ``getChessboardCorners()`` order (with the lens distortion applied)."""
        import cv2

        obj = np.asarray(self.spec.board().getChessboardCorners(), dtype=float)
        pts, _ = cv2.projectPoints(obj, self.rvec, self.tvec, self.intrinsics.matrix, self.intrinsics.dist_coeffs)
        return pts.reshape(-1, 2)


def render_charuco(spec: CharucoSpec, intrinsics: Intrinsics, pose: CameraPose, *,
                   light: PointLight | None = None, texture: BoardTexture | None = None,
                   supersample: int = 3, noise_dn: float = 1.0, blur_px: float = 0.0,
                   white_dn: float = 220.0, seed: int = 0, key: str = "charuco") -> CharucoView:
    """Render the board as the sample under ``intrinsics`` and ``pose``.

    Parameters
    ----------
    spec : CharucoSpec
    intrinsics : Intrinsics
    pose : CameraPose
        Camera pose in the sample frame (e.g. from :func:`look_at` or :func:`view_poses`).
    light : PointLight, optional
        Default: 1 W/sr, 1 m above the sample centre.
    texture : BoardTexture, optional
        Pass one to reuse its bitmap across views.
    supersample : int
        Sub-pixel rays per axis (anti-aliased edges matter for sub-pixel corners).
    noise_dn : float
        RMS Gaussian noise, DN (8-bit), drawn from ``noise_rng(seed, key)``.
    blur_px : float
        σ of a Gaussian blur (defocus stand-in), px; 0 for none.
    white_dn : float
        DN of white paper at the sample centre (brighter spots clip at 255).

    Returns
    -------
    CharucoView
    """
    import cv2

    light = light or PointLight(np.array([0.0, 0.0, 1.0]), 1.0)
    texture = texture or BoardTexture(spec)
    result = render_sample(Lambert(1.0), intrinsics, pose, light, spec.sample_size_m,
                           texture=texture, supersample=supersample)
    d = light.position_m
    centre_irradiance = float(np.max(light.intensity_w_sr)) * d[2] / float(d @ d) ** 1.5
    white_radiance = WHITE_ALBEDO / np.pi * centre_irradiance
    if not white_radiance > 0:
        raise ValueError("charuco: the light does not reach the sample centre")
    img = result.radiance_w_m2_sr * (white_dn / white_radiance)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise_dn > 0:
        img = img + noise_dn * noise_rng(seed, key).standard_normal(img.shape)
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    r_cb, t_cb = board_in_camera(spec, pose.rotation, pose.position_m)
    rvec = CameraPose(r_cb, -r_cb.T @ t_cb).rvec
    log.debug("charuco: rendered %s view from %s m, board rvec %s, tvec %s m", key, pose.position_m.tolist(),
              rvec.tolist(), t_cb.tolist())
    return CharucoView(image, intrinsics, pose, rvec, t_cb, spec)


def view_poses(n: int, distance_m: float = 0.45, max_tilt_rad: float = 0.6, seed: int = 0) -> list[CameraPose]:
    """``n`` varied camera poses looking at the sample, for calibration.

    Zenith angles spread over [0.15, ``max_tilt_rad``] rad and azimuths over the circle
    (golden-angle steps), distances within ±10 % of ``distance_m``, aim points within
    ±1.5 cm of the centre and image rolls within ±0.3 rad — deterministic for a seed.
    """
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):  # n views, not pixels
        theta = 0.15 + (max_tilt_rad - 0.15) * (i + 0.5) / n
        phi = i * np.pi * (3 - np.sqrt(5)) + rng.uniform(-0.2, 0.2)
        r = distance_m * rng.uniform(0.9, 1.1)
        c = r * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
        target = np.append(rng.uniform(-0.015, 0.015, 2), 0.0)
        roll = rng.uniform(-0.3, 0.3)
        poses.append(look_at(c, target, up=(np.sin(roll), np.cos(roll), 0.0)))
    return poses
