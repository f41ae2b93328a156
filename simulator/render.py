"""Rendering a flat BRDF sample as a pinhole camera sees it: pure, vectorized functions.

Scene (sample frame = the BRDF's local frame, docs/conventions.md): a square sample of side
``sample_size_m`` centred at the origin in the plane z = 0, normal +z; a point light of
radiant intensity I [W/sr] at ``L_p``; a pinhole camera with centre C. Per pixel:

1. the ray through the pixel centre (with radial distortion undone:
   :func:`processing.pinhole.invert_distortion`) meets z = 0 at P;
   pixels whose ray misses the sample (or hits its back) see a black background;
2. ωo = (C − P)/|C − P| and ωi = (L_p − P)/|L_p − P| from the finite distances, so every
   pixel has its own pair of directions (not the centre directions);
3. irradiance E = I · max(cos θi, 0) / |L_p − P|²  [W/m²] (inverse-square law: the source
   subtends dω = cos θ dA / r² of the patch dA);
4. radiance towards the camera L = f_r(ωi, ωo) · E  [W/(m² sr)] — the BRDF's definition
   for a single source collimated at P, optionally times an albedo texture.

Camera conventions are OpenCV's, so that ground truth can be compared with
``cv2.calibrateCamera``/``solvePnP`` directly: camera axes x right, y down, z forward;
a pose maps sample-frame points X to camera points x_c = R (X − C) = R X + t; pixel
(row i, column j) has its centre at image coordinates (u, v) = (j, i) (integer coordinates
are pixel centres, so a centred principal point is ((W − 1)/2, (H − 1)/2)); distortion is
OpenCV's radial k1, k2 (Brown–Conrady, no tangential terms). K, the lens model and its
inverse are :mod:`processing.pinhole`'s, the calibration's own.

Off-sample pixels carry NaN directions and points and zero radiance: use ``mask``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from processing.pinhole import PARALLEL_EPS, PinholeCamera, invert_distortion, normalized_to_rays

#: |R Rᵀ − 1| allowed for a rotation matrix (float64 round-off of composed rotations is
#: ~1e-15; 1e-9 still rejects a matrix that is not a rotation at all).
ROTATION_TOLERANCE = 1e-9

Texture = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Albedo texture: ``texture(x_m, y_m)`` (N,) sample-plane coordinates → factor (N,) ≥ 0
multiplying f_r (a spatially varying reflectance on top of a shift-invariant BRDF)."""


@dataclass(frozen=True)
class Intrinsics(PinholeCamera):
    """Pinhole intrinsics in pixels, OpenCV convention (integer coordinates = pixel centres):
    a :class:`~processing.pinhole.PinholeCamera` with a radial lens, validated.

    Parameters
    ----------
    fx, fy, cx, cy, width, height
        As :class:`~processing.pinhole.PinholeCamera`: focal lengths (> 0), principal point
        and image size (>= 1), px.
    k1, k2 : float
        Radial distortion x_d = x (1 + k1 r² + k2 r⁴), r in normalized image units
        (OpenCV's ``distCoeffs = (k1, k2, 0, 0, 0)``).
    """

    k1: float = 0.0
    k2: float = 0.0

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"intrinsics: {key} must be an integer >= 1 px, got {v!r}")
        for key in ("fx", "fy"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"intrinsics: {key} must be a finite focal length > 0 px, got {v!r}")
        for key in ("cx", "cy", "k1", "k2"):
            if not np.isfinite(getattr(self, key)):
                raise ValueError(f"intrinsics: {key} must be finite, got {getattr(self, key)!r}")

    @classmethod
    def centred(cls, width: int, height: int, fx: float, fy: float | None = None, **distortion) -> "Intrinsics":
        """Intrinsics with the principal point at the image centre ((W − 1)/2, (H − 1)/2)."""
        return cls(fx, fx if fy is None else fy, (width - 1) / 2, (height - 1) / 2, width, height, **distortion)

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV distortion coefficients (5,): (k1, k2, p1 = 0, p2 = 0, k3 = 0)."""
        return np.array([self.k1, self.k2, 0.0, 0.0, 0.0])


@dataclass(frozen=True, eq=False)
class CameraPose:
    """Camera extrinsics in the sample frame: x_c = R (X − C).

    Parameters
    ----------
    rotation : array (3, 3)
        R, sample frame → camera frame; its rows are the camera's x (right), y (down) and
        z (optical axis) in sample coordinates. Must be a proper rotation.
    position_m : array (3,)
        Camera centre C in the sample frame, m.
    """

    rotation: np.ndarray
    position_m: np.ndarray

    def __post_init__(self) -> None:
        r = np.array(self.rotation, dtype=float)
        c = np.array(self.position_m, dtype=float)
        if r.shape != (3, 3) or c.shape != (3,):
            raise ValueError(f"camera pose: rotation must be (3, 3) and position_m (3,), got {r.shape} and {c.shape}")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(c))):
            raise ValueError("camera pose: rotation and position_m must be finite")
        err = float(np.abs(r @ r.T - np.eye(3)).max())
        if err > ROTATION_TOLERANCE or np.linalg.det(r) < 0:
            raise ValueError("camera pose: rotation is not a proper rotation "
                             f"(|R Rᵀ − 1| = {err:.3g}, det = {np.linalg.det(r):.3g})")
        r.flags.writeable = False
        c.flags.writeable = False
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "position_m", c)

    @property
    def tvec(self) -> np.ndarray:
        """OpenCV translation t = −R C (3,), m."""
        return -self.rotation @ self.position_m

    @property
    def rvec(self) -> np.ndarray:
        """OpenCV Rodrigues vector of R (3,), rad."""
        return Rotation.from_matrix(self.rotation).as_rotvec()

    @property
    def optical_axis(self) -> np.ndarray:
        """The viewing direction (camera +z) in the sample frame (3,)."""
        return self.rotation[2].copy()

    @classmethod
    def from_rvec_tvec(cls, rvec, tvec) -> "CameraPose":
        """The pose of OpenCV's (rvec, tvec): x_c = R(rvec) X + tvec."""
        r = Rotation.from_rotvec(np.asarray(rvec, dtype=float).reshape(3)).as_matrix()
        return cls(r, -r.T @ np.asarray(tvec, dtype=float).reshape(3))


def look_at(camera_position, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)) -> CameraPose:
    """A camera at ``camera_position`` looking at ``target``, with ``up`` towards the image top.

    Parameters
    ----------
    camera_position, target : array (3,)
        Camera centre and the point on the optical axis, sample frame, m.
    up : array (3,)
        World direction that should appear upwards (−y_c) in the image. The default, the
        sample normal, puts the sample's far edge at the top. Where the optical axis is
        (anti)parallel to ``up`` (a camera straight above the sample) world +y is used
        instead, then world +x.

    Returns
    -------
    CameraPose
    """
    c = np.asarray(camera_position, dtype=float).reshape(3)
    f = np.asarray(target, dtype=float).reshape(3) - c
    norm = np.linalg.norm(f)
    if not norm > 0:
        raise ValueError(f"look_at: camera position {c.tolist()} and target coincide")
    f = f / norm
    for u in (np.asarray(up, dtype=float).reshape(3), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):
        x = np.cross(f, u)
        nx = np.linalg.norm(x)
        # 1e-9: sin of the angle between axis and up; below it the image roll is ill-defined
        if nx > 1e-9 * max(float(np.linalg.norm(u)), 1e-300):
            break
    x = x / nx
    y = np.cross(f, x)
    return CameraPose(np.stack([x, y, f]), c)


@dataclass(frozen=True, eq=False)
class PointLight:
    """An isotropic point source.

    Parameters
    ----------
    position_m : array (3,)
        Source position in the sample frame, m.
    intensity_w_sr : float or array (C,)
        Radiant intensity I, W/sr (>= 0); per channel for a coloured source.
    """

    position_m: np.ndarray
    intensity_w_sr: float | np.ndarray = 1.0

    def __post_init__(self) -> None:
        p = np.array(self.position_m, dtype=float)
        i = np.array(self.intensity_w_sr, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"point light: position_m must be a finite 3-vector, got {self.position_m!r}")
        if i.ndim > 1 or not np.all(np.isfinite(i)) or np.any(i < 0):
            raise ValueError(f"point light: intensity_w_sr must be finite and >= 0 W/sr, got {self.intensity_w_sr!r}")
        p.flags.writeable = False
        object.__setattr__(self, "position_m", p)
        object.__setattr__(self, "intensity_w_sr", i)

    @classmethod
    def from_irradiance(cls, position_m, irradiance_w_m2) -> "PointLight":
        """The source that gives irradiance E [W/m²] at the sample centre: I = E d² / cos θ."""
        p = np.asarray(position_m, dtype=float).reshape(3)
        d2 = float(p @ p)
        if not p[2] > 0:
            raise ValueError(f"point light: a source at z = {p[2]:g} m does not light the sample centre")
        return cls(p, np.asarray(irradiance_w_m2, dtype=float) * d2 * np.sqrt(d2) / p[2])


@dataclass(frozen=True)
class Vignetting:
    """Relative illumination of the image plane, a factor on the pixel's electron rate.

    Parameters
    ----------
    cos4 : bool
        Natural vignetting cos⁴α, α the angle between the pixel's ray and the optical axis
        (thin lens, Slama 1980 / any radiometry text).
    poly : tuple of float
        (a1, a2, …): a further factor 1 + a1 ρ² + a2 ρ⁴ + …, ρ the distance from the
        principal point divided by the image half-diagonal (ρ = 1 in the corners); for
        mechanical vignetting. The product is clipped at 0.
    """

    cos4: bool = False
    poly: tuple[float, ...] = ()

    def factor(self, intrinsics: Intrinsics) -> np.ndarray:
        """The factor (H, W) for every pixel (ones when nothing is switched on)."""
        return _vignetting(intrinsics, self.cos4, tuple(float(a) for a in self.poly)).copy()


@lru_cache(maxsize=8)
def _vignetting(k: Intrinsics, cos4: bool, poly: tuple[float, ...]) -> np.ndarray:
    f = np.ones((k.height, k.width))
    if cos4:
        rays = _camera_rays(k, 1)[0]
        f = f * rays[..., 2] ** 4  # rays are unit: z = cos α
    if poly:
        v, u = np.mgrid[0 : k.height, 0 : k.width].astype(float)
        rho2 = ((u - k.cx) ** 2 + (v - k.cy) ** 2) / ((k.width / 2) ** 2 + (k.height / 2) ** 2)
        f = f * np.maximum(np.polynomial.polynomial.polyval(rho2, (1.0, *poly)), 0.0)
    f.flags.writeable = False
    return f


def _subpixel_offsets(supersample: int) -> np.ndarray:
    """Sub-pixel sample offsets (S², 2) in px, a regular grid centred on the pixel centre."""
    o = (np.arange(supersample) + 0.5) / supersample - 0.5
    du, dv = np.meshgrid(o, o)
    return np.stack([du.ravel(), dv.ravel()], axis=-1)


@lru_cache(maxsize=8)
def _camera_rays(k: Intrinsics, supersample: int) -> np.ndarray:
    """Unit ray directions in the camera frame, (S², H, W, 3), one per sub-pixel sample.

    Cached (read-only) because every frame of a campaign reuses them.
    """
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(float)
    out = np.empty((supersample**2, k.height, k.width, 3))
    for s, (du, dv) in enumerate(_subpixel_offsets(supersample)):
        out[s] = normalized_to_rays(*invert_distortion((u + du - k.cx) / k.fx, (v + dv - k.cy) / k.fy, k.dist_coeffs))
    out.flags.writeable = False
    return out


def camera_rays(intrinsics: Intrinsics) -> np.ndarray:
    """Unit ray directions (H, W, 3) through the pixel centres, camera frame (z forward)."""
    return _camera_rays(intrinsics, 1)[0].copy()


@dataclass(frozen=True, eq=False)
class RenderResult:
    """What :func:`render_sample` computes, per pixel.

    Attributes
    ----------
    radiance_w_m2_sr : array (H, W) or (H, W, C)
        Radiance towards the camera [W/(m² sr)]; 0 on the background. A box average over
        the sub-pixel samples when rendered with ``supersample`` > 1.
    mask : array (H, W) bool
        The pixel-centre ray meets the sample's top face.
    wi, wo : array (H, W, 3)
        Unit ωi (towards the light) and ωo (towards the camera) at the pixel-centre
        surface point, sample frame; NaN off the sample.
    point_m : array (H, W, 3)
        The pixel-centre surface point P, m; NaN off the sample.
    irradiance_w_m2 : array (H, W) or (H, W, C)
        E at P (pixel centre), W/m²; 0 off the sample.
    meta : dict
        ``sample_size_m`` and ``supersample`` used.
    """

    radiance_w_m2_sr: np.ndarray
    mask: np.ndarray
    wi: np.ndarray
    wo: np.ndarray
    point_m: np.ndarray
    irradiance_w_m2: np.ndarray
    meta: dict = field(default_factory=dict)


def _hit_points(rays_cam: np.ndarray, pose: CameraPose, half_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices of the rays (M, 3) (camera frame) that meet the sample's top face, and
    their surface points P (n, 3), m."""
    c = pose.position_m
    if not c[2] > 0:  # on or below the plane: only the (black) back or the edge is visible
        return np.zeros(0, dtype=np.intp), np.zeros((0, 3))
    # R^T d component by component: elementwise work does not depend on BLAS threading,
    # which on a busy machine made the (M, 3) @ (3, 3) product several times slower.
    r = pose.rotation
    x, y, z = rays_cam[:, 0], rays_cam[:, 1], rays_cam[:, 2]
    dz = x * r[0, 2] + y * r[1, 2] + z * r[2, 2]
    down = dz < -PARALLEL_EPS
    t = -c[2] / np.where(down, dz, -1.0)
    px = c[0] + t * (x * r[0, 0] + y * r[1, 0] + z * r[2, 0])
    py = c[1] + t * (x * r[0, 1] + y * r[1, 1] + z * r[2, 1])
    idx = np.flatnonzero(down & (np.abs(px) <= half_m) & (np.abs(py) <= half_m))
    # z = 0 exactly: c + t d has ~1e-17 m of round-off, which would tilt ωi and ωo for nothing
    return idx, np.stack([px[idx], py[idx], np.zeros(idx.size)], axis=-1)


def _shade(model, light: PointLight | None, c: np.ndarray, p: np.ndarray, texture: Texture | None):
    """(radiance, irradiance, wi, wo) at surface points p (n, 3) for a camera at c."""
    to_cam = c - p
    wo = to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True)  # |C − P| >= C_z > 0
    n = p.shape[0]
    if light is None:
        wi = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n, 3)).copy()
        e = np.zeros(n)
    else:
        to_light = light.position_m - p
        d2 = np.einsum("ij,ij->i", to_light, to_light)
        # A light exactly at a surface point (d = 0) lights nothing there: cos θi = 0 in the limit.
        lit = d2 > 0
        inv_d = np.where(lit, 1.0 / np.sqrt(np.where(lit, d2, 1.0)), 0.0)
        wi = np.where(lit[:, None], to_light * inv_d[:, None], np.array([0.0, 0.0, 1.0]))
        e = np.where(lit, np.maximum(wi[:, 2], 0.0) * inv_d * inv_d, 0.0)
    f = np.asarray(model.eval(wi, wo), dtype=float)
    if texture is not None:
        tex = np.asarray(texture(p[:, 0], p[:, 1]), dtype=float)
        f = f * (tex[:, None] if f.ndim == 2 else tex)
    intensity = np.asarray(light.intensity_w_sr if light is not None else 0.0, dtype=float)
    e = e[:, None] * intensity if intensity.ndim == 1 else e * intensity
    if f.ndim == 2 and e.ndim == 1:
        radiance = f * e[:, None]
    elif f.ndim == 1 and e.ndim == 2:
        radiance = f[:, None] * e
    else:
        radiance = f * e
    return radiance, e, wi, wo


def render_sample(
    model,
    intrinsics: Intrinsics,
    pose: CameraPose,
    light: PointLight | None,
    sample_size_m: float,
    *,
    texture: Texture | None = None,
    supersample: int = 1,
) -> RenderResult:
    """Render the flat sample: per-pixel geometry and radiance (see the module notes).

    Parameters
    ----------
    model : processing.models.BRDF
        Anything with ``eval(wi, wo)`` on (N, 3) unit vectors returning f_r [1/sr] (N,)
        or (N, C).
    intrinsics : Intrinsics
    pose : CameraPose
    light : PointLight or None
        None renders a dark scene (zero radiance, ωi set to +z).
    sample_size_m : float
        Side of the square sample, m (> 0).
    texture : callable, optional
        Albedo factor ``texture(x_m, y_m)`` on f_r (:data:`Texture`).
    supersample : int
        S: radiance is the mean over S × S sub-pixel rays (anti-aliasing of edges and
        textures); the geometry returned is the pixel centre's.

    Returns
    -------
    RenderResult
    """
    if not (np.isfinite(sample_size_m) and sample_size_m > 0):
        raise ValueError(f"render: sample_size_m must be > 0 m, got {sample_size_m!r}")
    if isinstance(supersample, bool) or not isinstance(supersample, (int, np.integer)) or supersample < 1:
        raise ValueError(f"render: supersample must be an integer >= 1, got {supersample!r}")
    h, w = intrinsics.height, intrinsics.width
    half = 0.5 * sample_size_m
    c = pose.position_m
    channels = _channels(model, light)
    rshape = (h * w,) if channels is None else (h * w, channels)

    # The pixel-centre geometry (for S odd the centre is one of the sub-samples; recomputing
    # it separately keeps the code simple at the cost of one extra ray set).
    centre_rays = _camera_rays(intrinsics, 1)[0].reshape(-1, 3)
    idx, p = _hit_points(centre_rays, pose, half)
    rad_c, e_c, wi_c, wo_c = _shade(model, light, c, p, texture)
    mask = np.zeros(h * w, dtype=bool)
    mask[idx] = True
    nan3 = np.full((h * w, 3), np.nan)
    wi, wo, point = nan3.copy(), nan3.copy(), nan3
    wi[idx], wo[idx], point[idx] = wi_c, wo_c, p
    irr = np.zeros((h * w,) if e_c.ndim == 1 else (h * w, e_c.shape[1]))
    irr[idx] = e_c

    radiance = np.zeros(rshape)
    if supersample == 1:
        radiance[idx] = rad_c
    else:
        for rays in _camera_rays(intrinsics, supersample):
            sidx, sp = _hit_points(rays.reshape(-1, 3), pose, half)
            radiance[sidx] += _shade(model, light, c, sp, texture)[0]
        radiance /= supersample**2

    def img(a):
        return a.reshape((h, w) + a.shape[1:])

    return RenderResult(img(radiance), img(mask), img(wi), img(wo), img(point), img(irr),
                        meta={"sample_size_m": float(sample_size_m), "supersample": int(supersample)})


def _channels(model, light: PointLight | None) -> int | None:
    mc = getattr(model, "channels", None)
    lc = None
    if light is not None and np.ndim(light.intensity_w_sr) == 1:
        lc = int(np.shape(light.intensity_w_sr)[0])
    if mc is not None and lc is not None and mc != lc:
        raise ValueError(f"render: the model has {mc} channels but the light {lc}")
    return mc if mc is not None else lc
