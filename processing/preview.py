"""Rendered previews of a BRDF: a unit sphere under a point light and under an environment.

A person judges a measured BRDF faster from a picture of a sphere than from an error number;
this is our own small renderer for the processing report (no ray tracer: one sphere, one
camera, closed-form lights), and :func:`preview_figure` puts the products side by side with
the truth and their relative-error images.

Scene (the camera frame: x right, y up, z towards the camera)
--------------------------------------------------------------
- **Camera**: orthographic, looking down −z, so every pixel sees the sphere along
  ωo = +z; the unit sphere fills the image. Pixel (row, column) sits at its centre,
  x = (column + ½)/size·2 − 1, y = 1 − (row + ½)/size·2; pixels with x² + y² >= 1 are off the
  sphere (NaN in the image, :func:`sphere_mask`).
- **Shading frame** per pixel: the normal n = (x, y, √(1 − x² − y²)) and the tangent
  t = (up × n)/|up × n| with up = +y — the circles of latitude about the image's vertical
  axis, as on a sphere turned on a lathe — rotated by ``rotation_deg`` about n, and
  b = n × t. The BRDF gets ωi, ωo in (t, b, n) coordinates (z = the normal), so an
  anisotropic BRDF renders with its x axis along those circles everywhere. up × n vanishes
  only at n = ±up, which lie on the silhouette, never at a pixel centre.
- **Point light** (``light="point"``): a distant directional light of irradiance E (normal to
  it) from :data:`POINT_LIGHT_DIRECTION`, 40° from the view towards the upper left:
  L = f_r(ωi, ωo) · max(0, cos θi) · E (docs/conventions.md).
- **Environment** (``light="environment"``, :data:`STUDIO`): a studio gradient, radiance
  L_e(ω) = a + b (up · ω) from ``nadir`` straight down to ``zenith`` straight up (linear in
  the direction, so smooth everywhere), plus a sun: a directional light of irradiance
  ``sun_irradiance`` from ``sun_direction`` (upper right, in front), done exactly like the
  point light.

The environment's quadrature
----------------------------
The gradient is integrated in each pixel's shading frame by a fixed set of K directions
(:func:`environment_directions`) distributed as cos θ / π over the upper hemisphere
(Malley's method: points on the unit disk lifted to the hemisphere), so
L = (π / K) Σ_k f_r(ω_k, ωo) L_e(ω_k): every evaluation lies above the horizon (none is
spent on the half of a sphere of directions behind the surface), and the cosine's kink at
the horizon is not in the integrand. The K/2 disk radii are stratified (stratum j of r²
in [j, j + 1)·2/K), each point's height is the mean of cos θ over its stratum, and every
point has a partner turned by 180° about n (azimuths: golden-angle steps): then
Σ_k ω_k = K (0, 0, 2/3) exactly, the first moment of cos θ/π, so the gradient — linear in
ω — is integrated **exactly** for a Lambertian surface, and any BRDF's diffuse part is
lit without quadrature error. A glossy lobe narrower than the points' spacing (~13° at K = 128)
would alias into a pattern fixed to the directions that could pass for a feature of the
BRDF; the set is therefore turned about n by a seeded random angle per pixel (``seed``):
the pattern becomes pixel noise, which reads as what it is. The result is deterministic
(the same seed, the same image), and images compared with each other use the same rule.
The noise is worst at the limb, where a glossy lobe seen at grazing lies near the horizon
and cosine-distributed directions are sparse: for the demo's Cook–Torrance (m = 0.25) the
relative L2 error against K = 2048 is 0.5 % at K = 128 where n_z > 0.5, ~10 % over the
whole disk (measured; the rim's few bright pixels carry it).

Cost: the environment needs pixels × K evaluations (size 96: 7,238 pixels on the sphere;
K = 128: 0.93 M), batched in chunks of :data:`CHUNK` pairs. An analytic model evaluates
~10⁷ pairs/s (Cook–Torrance: 0.1 s for that image), a
:class:`processing.scattered.ScatteredBRDF` ~5·10⁴ (a k-d tree query and a local quadratic
fit per pair: ~20 µs with 5,000 samples and k = 100): its environment would take 20–70 s
(load), so :func:`preview_settings` renders figures that contain one at 64 px with 48
directions (:data:`SCATTERED_SIZE`, :data:`SCATTERED_DIRECTIONS`: ~3.5 s;
``benchmarks/bench_preview.py``).

Values: any object with ``eval(wi, wo)`` on unit (N, 3) arrays returning (N,) or (N, C)
f_r [1/sr] can be rendered (models, ScatteredBRDF, TextureBRDF, MERLBRDF, IsotropicTable).
A value that is not finite — NaN below the horizon, or no data above it (a texture's zenith
limit, a reconstruction's coverage, MERL's invalid bins) — counts as 0, so NaN never reaches
a pixel on the sphere; those above the horizon are counted in the figure's notes.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np
import numpy.typing as npt

from .figures import fmt, new_figure, save_figure

__all__ = ["render_sphere", "preview_figure", "preview_settings", "sphere_mask", "sphere_normals",
           "shading_frames", "environment_directions", "Environment", "STUDIO", "POINT_LIGHT_DIRECTION",
           "LIGHTS", "DEFAULT_SIZE", "DEFAULT_DIRECTIONS", "SCATTERED_SIZE", "SCATTERED_DIRECTIONS"]

log = logging.getLogger(__name__)

LIGHTS = ("point", "environment")

#: The camera looks down −z: every pixel's ωo, in the camera frame.
VIEW = np.array([0.0, 0.0, 1.0])
#: The world's up (the image's vertical), for the tangents and the studio gradient.
UP = np.array([0.0, 1.0, 0.0])


def _direction(angle_from_view_deg: float, azimuth_deg: float) -> np.ndarray:
    """A unit vector ``angle_from_view_deg`` from +z, at image azimuth ``azimuth_deg``
    (0: right, 90: up)."""
    a, p = math.radians(angle_from_view_deg), math.radians(azimuth_deg)
    return np.array([math.sin(a) * math.cos(p), math.sin(a) * math.sin(p), math.cos(a)])


#: The point light: 40° from the view towards the upper left, a classic key light (the
#: highlight sits between the centre and the upper-left limb, the terminator is visible).
POINT_LIGHT_DIRECTION = _direction(40.0, 135.0)


@dataclass(frozen=True)
class Environment:
    """The studio environment: a gradient L_e(ω) = a + b (up · ω) from ``nadir`` (straight
    down) to ``zenith`` (straight up) [W/(m² sr)], and a sun of ``sun_irradiance`` [W/m²]
    from ``sun_direction`` (camera frame, unit)."""

    zenith: float = 1.0
    nadir: float = 0.05
    sun_direction: tuple = tuple(_direction(50.0, 40.0))
    sun_irradiance: float = 2.0

    def __post_init__(self) -> None:
        for key in ("zenith", "nadir", "sun_irradiance"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"Environment: {key} must be a finite number >= 0, got {v!r}")
        s = np.asarray(self.sun_direction, dtype=np.float64)
        if s.shape != (3,) or not np.all(np.isfinite(s)) or abs(float(s @ s) - 1.0) > 1e-9:
            raise ValueError(f"Environment: sun_direction must be a unit 3-vector, got {self.sun_direction!r}")

    @property
    def gradient(self) -> tuple[float, float]:
        """(a, b) of L_e(ω) = a + b (up · ω)."""
        return 0.5 * (self.zenith + self.nadir), 0.5 * (self.zenith - self.nadir)


#: The environment of the previews.
STUDIO = Environment()

#: Image size and environment directions of a preview figure; figures holding a
#: ScatteredBRDF use the smaller pair (module notes: ~20 µs per evaluation).
DEFAULT_SIZE, DEFAULT_DIRECTIONS = 96, 128
SCATTERED_SIZE, SCATTERED_DIRECTIONS = 64, 48
MIN_SIZE = 8

#: Direction pairs per ``eval`` call: big enough to amortize a call's overhead (a k-d tree
#: query), small enough that a model's temporaries stay in tens of MB.
CHUNK = 1 << 16

#: Relative-error images divide by max(t, FLOOR × the truth image's 99th percentile): dark
#: pixels (the terminator, the limb) would otherwise show huge ratios of tiny differences.
ERROR_FLOOR = 0.01
#: The error images' colour range (log): 0.1 % to 100 %.
ERROR_RANGE = (1e-3, 1.0)
#: The tonemap maps this percentile of the reference image (truth, or the first) to white.
EXPOSURE_PERCENTILE = 99.0


# ----------------------------------------------------------------------------- geometry


def _check_size(size: object, what: str = "render_sphere") -> int:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < MIN_SIZE:
        raise ValueError(f"{what}: size must be an integer >= {MIN_SIZE} (pixels across the sphere), got {size!r}")
    return int(size)


def sphere_mask(size: int) -> np.ndarray:
    """(size, size) bool: the pixels whose centre lies on the sphere (x² + y² < 1)."""
    c = (np.arange(_check_size(size, "sphere_mask")) + 0.5) / size * 2.0 - 1.0
    return c[None, :] ** 2 + c[:, None] ** 2 < 1.0


def sphere_normals(size: int) -> np.ndarray:
    """(P, 3) unit normals of the pixels of :func:`sphere_mask`, in row-major order
    (camera frame; n_z > 0)."""
    mask = sphere_mask(size)
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x = np.broadcast_to(c[None, :], mask.shape)[mask]
    y = np.broadcast_to(-c[:, None], mask.shape)[mask]
    z = np.sqrt(np.maximum(1.0 - x * x - y * y, 0.0))
    n = np.stack([x, y, z], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def shading_frames(normals: npt.ArrayLike, rotation_deg: float = 0.0) -> np.ndarray:
    """(P, 3, 3) rows t, b, n of each pixel's shading frame (module notes): a world vector
    w has local coordinates ``frames @ w``."""
    n = np.asarray(normals, dtype=np.float64)
    t = np.cross(UP, n)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)  # |up × n| = √(1 − n_y²) > 0 on the open disk
    b = np.cross(n, t)
    if rotation_deg:
        a = math.radians(rotation_deg)
        t, b = math.cos(a) * t + math.sin(a) * b, math.cos(a) * b - math.sin(a) * t
    return np.stack([t, b, n], axis=-2)


def environment_directions(count: int = DEFAULT_DIRECTIONS) -> np.ndarray:
    """(count, 3) unit directions in the shading frame, cos θ/π-distributed, whose sum is
    exactly count · (0, 0, 2/3) (module notes); each stands for a solid-angle weight of
    π/count times cos θ. ``count``: even, >= 2."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 2 or count % 2:
        raise ValueError(f"environment_directions: count must be an even integer >= 2, got {count!r}")
    m = int(count) // 2
    j = np.arange(m, dtype=np.float64)
    # mean of cos θ = √(1 − r²) over r² in [j/m, (j+1)/m): the heights telescope to 2/3 on average
    z = (2.0 / 3.0) * m * ((1.0 - j / m) ** 1.5 - (1.0 - (j + 1.0) / m) ** 1.5)
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = j * math.pi * (3.0 - math.sqrt(5.0))  # golden-angle steps
    half = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    partner = half * np.array([-1.0, -1.0, 1.0])  # turned by 180° about n: the x, y sums cancel exactly
    return np.concatenate([half, partner])


# ----------------------------------------------------------------------------- rendering


@dataclass(frozen=True)
class _Render:
    image: np.ndarray  # (size, size) or (size, size, C); NaN off the sphere
    missing: int  # evaluations above the horizon without a finite value (counted as 0)
    evaluations: int


def _evaluate(brdf: Any, wi: np.ndarray, wo: np.ndarray, what: str) -> tuple[np.ndarray, int, bool]:
    """f_r at (N, 3) pairs, chunked, as (N, C) (C = 1 without channels); non-finite -> 0.

    Returns (values, how many non-finite with both directions above the horizon, whether the
    BRDF has a channel axis)."""
    n = wi.shape[0]
    parts, channels = [], None
    for s in range(0, max(n, 1), CHUNK):
        f = np.asarray(brdf.eval(wi[s:s + CHUNK], wo[s:s + CHUNK]), dtype=np.float64)
        k = min(CHUNK, n - s)
        if f.shape[:1] != (k,) or f.ndim > 2:
            raise ValueError(f"{what}: {type(brdf).__name__}.eval returned shape {f.shape} for {k} direction pairs; "
                             f"expected ({k},) or ({k}, C)")
        channels = f.ndim == 2 if channels is None else channels
        parts.append(f.reshape(k, -1))
    f = np.concatenate(parts) if parts else np.zeros((0, 1))
    bad = ~np.isfinite(f)
    above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    missing = int((bad & above[:, None]).any(axis=1).sum())
    return np.where(bad, 0.0, f), missing, bool(channels)


def _point(brdf: Any, frames: np.ndarray, light: np.ndarray, irradiance: float,
           what: str) -> tuple[np.ndarray, int, bool, int]:
    """L = f_r · max(0, cos θi) · E per pixel: (P, C), missing, channels, evaluations."""
    li = frames @ light  # (P, 3) local light directions
    vo = frames[:, :, 2]  # local coordinates of VIEW = +z: the frames' third column
    lit = li[:, 2] > 0  # unlit pixels are 0: no evaluation (a BRDF may be NaN below the horizon)
    f, missing, channels = _evaluate(brdf, li[lit], vo[lit], what)
    out = np.zeros((li.shape[0], f.shape[1]))
    out[lit] = f * (irradiance * li[lit, 2])[:, None]
    return out, missing, channels, int(lit.sum())


def _environment(brdf: Any, frames: np.ndarray, env: Environment, directions: int, seed: int,
                 what: str) -> tuple[np.ndarray, int, bool, int]:
    """The gradient by the quadrature of :func:`environment_directions` plus the sun (module notes)."""
    sun, missing, channels, n_sun = _point(brdf, frames, np.asarray(env.sun_direction, dtype=np.float64),
                                           env.sun_irradiance, what)
    base = environment_directions(directions)
    K, P = base.shape[0], frames.shape[0]
    gamma = np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi, P)  # per-pixel turn about n
    cg, sg = np.cos(gamma), np.sin(gamma)
    up = frames @ UP  # (P, 3) local coordinates of up
    vo = frames[:, :, 2]
    a, b = env.gradient
    sky = np.zeros((P, sun.shape[1]))
    step = max(1, CHUNK // K)
    for s in range(0, P, step):
        c, sn = cg[s:s + step, None], sg[s:s + step, None]
        wi = np.stack([c * base[:, 0] - sn * base[:, 1], sn * base[:, 0] + c * base[:, 1],
                       np.broadcast_to(base[:, 2], c.shape[:1] + base.shape[:1])], axis=-1)  # (p, K, 3)
        wo = np.broadcast_to(vo[s:s + step, None, :], wi.shape)
        f, m, _ = _evaluate(brdf, wi.reshape(-1, 3), wo.reshape(-1, 3), what)
        missing += m
        radiance = a + b * np.einsum("pki,pi->pk", wi, up[s:s + step])  # L_e of each direction
        sky[s:s + step] = (math.pi / K) * np.einsum("pkc,pk->pc", f.reshape(wi.shape[0], K, -1), radiance)
    return sun + sky, missing, channels, n_sun + P * K


def preview_scene(what: str, size: object, light: str, light_direction: npt.ArrayLike | None, irradiance: object,
           environment: object) -> tuple[int, np.ndarray]:
    """The checked scene arguments of a render (this module's and processing.preview_mitsuba's):
    (size, the unit point-light direction)."""
    size = _check_size(size, what)
    if light not in LIGHTS:
        raise ValueError(f"{what}: light must be one of {', '.join(map(repr, LIGHTS))}, got {light!r}")
    if not (isinstance(irradiance, (int, float, np.floating, np.integer)) and math.isfinite(irradiance)
            and irradiance >= 0):
        raise ValueError(f"{what}: irradiance must be a finite number >= 0 [W/m²], got {irradiance!r}")
    if not isinstance(environment, Environment):
        raise ValueError(f"{what}: environment must be a processing.preview.Environment, "
                         f"got {type(environment).__name__}")
    lvec = POINT_LIGHT_DIRECTION if light_direction is None else np.asarray(light_direction, dtype=np.float64)
    norm = float(np.linalg.norm(lvec)) if lvec.shape == (3,) else float("nan")
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError(f"{what}: light_direction must be a non-zero finite 3-vector (camera frame: x right, "
                         f"y up, z towards the camera), got {light_direction!r}")
    return size, lvec / norm


def _render(brdf: Any, *, size: int, light: str, light_direction: npt.ArrayLike | None = None, irradiance: float = 1.0,
            environment: Environment = STUDIO, directions: int = DEFAULT_DIRECTIONS, rotation_deg: float = 0.0,
            seed: int = 0) -> _Render:
    what = "render_sphere"
    size, lvec = preview_scene(what, size, light, light_direction, irradiance, environment)
    if not callable(getattr(brdf, "eval", None)):
        raise ValueError(f"{what}: brdf must have an eval(wi, wo) method, got {type(brdf).__name__}")
    if not (isinstance(rotation_deg, (int, float, np.floating, np.integer)) and math.isfinite(rotation_deg)):
        raise ValueError(f"{what}: rotation_deg must be a finite angle [deg], got {rotation_deg!r}")
    frames = shading_frames(sphere_normals(size), float(rotation_deg))
    if light == "point":
        values, missing, channels, n = _point(brdf, frames, lvec, float(irradiance), what)
    else:
        values, missing, channels, n = _environment(brdf, frames, environment, directions, int(seed), what)
    mask = sphere_mask(size)
    image = np.full(mask.shape + (values.shape[1],), np.nan)
    image[mask] = values
    return _Render(image if channels else image[..., 0], missing, n)


def render_sphere(brdf: Any, *, size: int = 128, light: str = "point", light_direction: npt.ArrayLike | None = None,
                  irradiance: float = 1.0, environment: Environment = STUDIO, directions: int = DEFAULT_DIRECTIONS,
                  rotation_deg: float = 0.0, seed: int = 0) -> np.ndarray:
    """Radiance image [W/(m² sr)] of a unit sphere of ``brdf`` (module notes).

    Parameters
    ----------
    brdf : object with ``eval(wi, wo)``
        Unit (N, 3) directions in the local frame (z = the normal) -> (N,) or (N, C) f_r [1/sr].
    size : int
        Pixels across the sphere (>= 8).
    light : {"point", "environment"}
    light_direction : 3-vector, optional
        Towards the point light, camera frame (x right, y up, z towards the camera);
        default :data:`POINT_LIGHT_DIRECTION`. Normalized.
    irradiance : float
        E of the point light [W/m²], normal to it.
    environment : Environment
        The environment's gradient and sun (default :data:`STUDIO`).
    directions : int
        K of the environment's quadrature (even).
    rotation_deg : float
        Turns every pixel's tangent about its normal (an anisotropic sample turned on its mount).
    seed : int
        The per-pixel turns of the environment's directions.

    Returns
    -------
    ndarray (size, size) or (size, size, C)
        Radiance; NaN off the sphere (:func:`sphere_mask`), finite on it.
    """
    r = _render(brdf, size=size, light=light, light_direction=light_direction, irradiance=irradiance,
                environment=environment, directions=directions, rotation_deg=rotation_deg, seed=seed)
    if r.missing:
        log.info("render_sphere: %d of %d evaluations of %r had no finite value above the horizon (counted as 0)",
                 r.missing, r.evaluations, brdf)
    return r.image


# ----------------------------------------------------------------------------- the figure


def preview_settings(brdfs: Iterable[object]) -> tuple[int, int, str]:
    """(size, directions, why) for a figure of ``brdfs`` (module notes: the cost of a
    ScatteredBRDF's evaluation); every image of one figure uses the same, so that they are
    compared under one rule."""
    scattered = sys.modules.get("processing.scattered")  # not loaded: nothing can be a ScatteredBRDF
    if scattered is not None and any(isinstance(b, scattered.ScatteredBRDF) for b in brdfs):
        return (SCATTERED_SIZE, SCATTERED_DIRECTIONS,
                f"{SCATTERED_SIZE} px, {SCATTERED_DIRECTIONS} environment directions (a reconstruction from scattered "
                "samples costs ~20 µs an evaluation)")
    return DEFAULT_SIZE, DEFAULT_DIRECTIONS, f"{DEFAULT_SIZE} px, {DEFAULT_DIRECTIONS} environment directions"


def _channels(img: np.ndarray) -> np.ndarray:
    return img if img.ndim == 3 else img[..., None]


def _comparable(f: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """(f, t) as (S, S, C) with one C: a single channel is compared with every channel of
    the other; other channel counts by their means (and a note)."""
    f, t = _channels(f), _channels(t)
    if f.shape[2] == t.shape[2] or 1 in (f.shape[2], t.shape[2]):
        return f, t, ""
    return (f.mean(axis=2, keepdims=True), t.mean(axis=2, keepdims=True),
            f"{f.shape[2]} channels against the truth's {t.shape[2]}: compared by their means")


def relative_error(f: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, float]:
    """(per-pixel |f − t| / max(|t|, floor), relative L2 error ‖f − t‖ / ‖t‖ over the sphere)
    of two renders of one size; channels: |·| is the norm over them. NaN off the sphere."""
    f, t, _ = _comparable(f, t)
    on = np.isfinite(t[..., 0]) & np.isfinite(f[..., 0])
    d = np.linalg.norm(f - t, axis=2)
    tn = np.linalg.norm(np.broadcast_to(t, np.broadcast_shapes(f.shape, t.shape)), axis=2)
    ref = np.percentile(tn[on], EXPOSURE_PERCENTILE) if on.any() else 0.0
    floor = ERROR_FLOOR * ref if ref > 0 else np.finfo(np.float64).tiny
    per_pixel = np.where(on, d / np.maximum(np.where(on, tn, 1.0), floor), np.nan)
    num, den = float(np.sqrt(np.sum(d[on] ** 2))), float(np.sqrt(np.sum(tn[on] ** 2)))
    total = num / den if den > 0 else (0.0 if num == 0 else math.inf)
    return per_pixel, total


def _exposure(reference: np.ndarray) -> float:
    v = _channels(reference)
    v = v[np.isfinite(v[..., 0])]
    p = float(np.percentile(v, EXPOSURE_PERCENTILE)) if v.size else 0.0
    p = p if p > 0 else (float(v.max()) if v.size else 0.0)
    return 1.0 / p if p > 0 else 1.0


def _srgb(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) of values in [0, 1]."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def tonemap(image: np.ndarray, exposure: float) -> np.ndarray:
    """(S, S, 4) RGBA for display: sRGB of clip(L · exposure, 0, 1) (three channels as RGB,
    any other count as grey of their mean); off the sphere transparent."""
    v = _channels(image)
    rgb = v if v.shape[2] == 3 else np.repeat(v.mean(axis=2, keepdims=True), 3, axis=2)
    on = np.isfinite(rgb[..., 0])
    out = np.zeros(rgb.shape[:2] + (4,))
    out[..., :3] = _srgb(np.where(on[..., None], rgb, 0.0) * exposure)
    out[..., 3] = on
    return out


def preview_figure(path: str | os.PathLike[str], brdfs: Mapping[str, object], truth: Any = None, *,
                   size: int | None = None,
                   directions: int | None = None, environment: Environment = STUDIO, seed: int = 0,
                   notes: list[str] | None = None,
                   rendered: Mapping[str, Mapping[str, np.ndarray]] | None = None) -> dict[str, dict[str, float]]:
    """A PNG grid of rendered spheres: one column per BRDF (and the truth's first, when
    given; then one per image pair of ``rendered``), rows the point light and the
    environment; with a truth, below each render its relative-error image
    (|f − t| / max(t, floor), log colour scale) and the image's relative L2 error in its title.

    Every image of a row shares one exposure — the truth's (else the first BRDF's) 99th
    percentile maps to white — and the sRGB transfer curve.

    Parameters
    ----------
    path : path-like
        The PNG written.
    brdfs : mapping of str -> object with ``eval``
        Name (the column's title, e.g. "textures.exr") -> BRDF; at least one.
    truth : object with ``eval``, optional
    size, directions : int, optional
        Image size and environment directions; default :func:`preview_settings`.
    environment : Environment
    seed : int
    notes : list, optional
        Notes on the renders (evaluations without a value, channel mismatches) are appended.
    rendered : mapping of str -> {"point": image, "environment": image}, optional
        Columns rendered elsewhere of this figure's scene and size (radiance, NaN off the
        sphere, e.g. :func:`processing.preview_mitsuba.preview_images_mitsuba`'s), shown and
        judged against the truth like the BRDFs'.

    Returns
    -------
    dict
        Name -> {"point": e, "environment": e}, the relative L2 errors against the truth
        (empty without one).
    """
    from matplotlib.colors import LogNorm

    brdfs, rendered = dict(brdfs), dict(rendered or {})
    if not brdfs and not rendered:
        raise ValueError("preview_figure: no BRDF to render; pass at least one name -> BRDF")
    auto_size, auto_dirs, _ = preview_settings(list(brdfs.values()) + ([truth] if truth is not None else []))
    size = auto_size if size is None else _check_size(size, "preview_figure")
    directions = auto_dirs if directions is None else directions
    if truth is not None and "truth" in brdfs | rendered:
        raise ValueError("preview_figure: 'truth' names the truth's column; give that BRDF another name")
    for name, images in rendered.items():
        if name in brdfs:
            raise ValueError(f"preview_figure: {name!r} names both a BRDF and a rendered column")
        shapes = {light: np.shape(images[light]) if isinstance(images, Mapping) and light in images else None
                  for light in LIGHTS}
        if any(s is None or s[:2] != (size, size) or len(s) not in (2, 3) for s in shapes.values()):
            raise ValueError(f"preview_figure: rendered {name!r} must hold a (size, size) or (size, size, C) image "
                             f"for each of {', '.join(map(repr, LIGHTS))} at size {size}; got shapes {shapes}")
    columns = ({"truth": truth} if truth is not None else {}) | brdfs
    renders: dict[str, dict[str, np.ndarray]] = {}
    for name, brdf in columns.items():
        renders[name] = {}
        for light in LIGHTS:
            r = _render(brdf, size=size, light=light, environment=environment, directions=directions, seed=seed)
            renders[name][light] = r.image
            if r.missing and notes is not None:
                notes.append(f"{name}, {light}: {r.missing} of {r.evaluations} evaluations above the horizon had no "
                             "value (beyond the product's zenith limit or coverage) and count as 0")
    for name, images in rendered.items():
        renders[name] = {light: np.asarray(images[light], dtype=np.float64) for light in LIGHTS}
    columns |= dict.fromkeys(rendered)
    products = list(brdfs) + list(rendered)
    reference = "truth" if truth is not None else products[0]
    exposure = {light: _exposure(renders[reference][light]) for light in LIGHTS}
    errors: dict[str, dict[str, float]] = {}
    maps: dict[str, dict[str, np.ndarray]] = {}
    if truth is not None:
        for name in products:
            errors[name], maps[name] = {}, {}
            for light in LIGHTS:
                maps[name][light], errors[name][light] = relative_error(renders[name][light], renders["truth"][light])
            why = _comparable(renders[name]["point"], renders["truth"]["point"])[2]
            if why and notes is not None:
                notes.append(f"{name}: {why}")
    rows = [(light, kind) for light in LIGHTS for kind in (("render", "error") if truth is not None else ("render",))]
    fig = new_figure(1.9 * len(columns) + (1.1 if truth is not None else 0.3), 2.0 * len(rows) + 0.3)
    axes = fig.subplots(len(rows), len(columns), squeeze=False)
    norm = LogNorm(*ERROR_RANGE, clip=True)
    for i, (light, kind) in enumerate(rows):
        shown = None
        for j, name in enumerate(columns):
            ax = axes[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_visible(False)
            if j == 0:
                ax.set_ylabel({"point": "point light", "environment": "environment"}[light]
                              + ("" if kind == "render" else ": rel. error"))
            if kind == "render":
                ax.imshow(tonemap(renders[name][light], exposure[light]), interpolation="nearest")
                if i == 0:
                    ax.set_title(name, fontsize=9)
                continue
            if name == "truth":
                ax.text(0.5, 0.5, "reference", transform=ax.transAxes, ha="center", va="center", color="0.5")
                continue
            e = maps[name][light]
            shown = ax.imshow(np.where(np.isfinite(e), np.maximum(e, ERROR_RANGE[0]), np.nan), cmap="magma", norm=norm,
                              interpolation="nearest")
            ax.set_title(f"rel. L2 {fmt(errors[name][light], '.2%')}", fontsize=8)
        if shown is not None:
            fig.colorbar(shown, ax=axes[i, :].tolist(), shrink=0.85, extend="both",
                         label="|f − t| / max(t, 1 %·p99)")
    save_figure(fig, path)
    return errors
