"""What a photocell behind a picoammeter reads, from the BRDF, the geometry and the noise.

Signal. A point light of radiant intensity I [W/sr] at distance d_L gives the irradiance
E⊥ = I/d_L² normal to the beam, E⊥ cos θi on the sample. The sample's radiance towards ω is
L(ω) = f_r(ωi, ω) E⊥ cos θi. The detector, at distance d_D with an entrance aperture of
diameter a, collects from a field of view that lies inside the lit area (an overfilled
field stop, so the projected viewed area A_view is constant) the power

    P = A_view · ∫_aperture L(ω) dω = A_view · E⊥ cos θi · ∫_aperture f_r(ωi, ω) dω,

integrated over the aperture's solid angle by Gauss quadrature on the disc (a narrow lobe
seen through a finite aperture is averaged, not point-sampled). The photocurrent is
R·P (responsivity R [A/W]) plus the dark current. Where ωi and ωo are closer than the
rig's ``min_separation_deg`` the detector head shadows the sample: only dark current.

Noise (all Gaussian; at ≥ 1e5 electrons per integration shot noise is Gaussian to
better than 0.3 %): shot noise of signal and dark current, σ² = q (I_s + I_d) / t_int;
read noise σ_r; then the meter's range (auto: the smallest range holding the value) and its
resolution (range / 200,000, the 6485's 5½ digits). Over the top range (or a fixed range)
the reading is over-range, as on the real meter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.kinematics import Geometry, directions, separation_deg

from .noise import configuration_hash, normals

ELEMENTARY_CHARGE_C = 1.602176634e-19
#: The Keithley 6485's ranges [A] and its resolution in counts per range.
RANGES_A = tuple(2.0 * 10.0**e for e in range(-9, -1))
COUNTS_PER_RANGE = 200_000


@dataclass(frozen=True)
class PhotocellModel:
    """Sensor constants of the simulated photocell and meter (SI units)."""

    responsivity_a_per_w: float = 0.5
    view_area_m2: float = 1e-4
    dark_current_a: float = 2e-13
    read_noise_a: float = 2e-14
    integration_s: float = 0.02  # 1 PLC at 50 Hz
    readout_s: float = 0.005
    range_a: float | None = None  # None = auto range
    aperture_nodes: tuple[int, int] = (12, 24)  # (radial, angular) quadrature order

    def __post_init__(self):
        for key in ("responsivity_a_per_w", "view_area_m2", "integration_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"simulated photocell: {key} must be > 0, got {getattr(self, key)!r}")
        for key in ("dark_current_a", "read_noise_a", "readout_s"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"simulated photocell: {key} must be >= 0, got {getattr(self, key)!r}")
        if self.range_a is not None and self.range_a not in RANGES_A:
            raise ValueError(f"simulated photocell: range_a {self.range_a!r} is not a range of the meter {RANGES_A}")


def aperture_integral(model, wi: np.ndarray, wo: np.ndarray, half_angle_rad: float, nodes=(12, 24)) -> np.ndarray:
    """∫ f_r(ωi, ω) dω over a cone of half angle α around ωo [sr·(1/sr)], vectorized.

    Gauss–Legendre in the polar angle r ∈ [0, α] (weight sin r) and the trapezoid rule in
    the azimuth ψ (exact for periodic integrands). Returns the leading shape of ωi/ωo
    (plus the model's channel axis).
    """
    wi, wo = np.broadcast_arrays(np.asarray(wi, dtype=float), np.asarray(wo, dtype=float))
    lead = wo.shape[:-1]
    flat_i, flat_o = wi.reshape(-1, 3), wo.reshape(-1, 3)
    per_chunk = max(1, _CHUNK_EVALS // (nodes[0] * nodes[1]))  # bounds the node arrays' memory
    parts = [_aperture_integral(model, flat_i[k:k + per_chunk], flat_o[k:k + per_chunk], half_angle_rad, nodes)
             for k in range(0, len(flat_o), per_chunk)]
    out = np.concatenate(parts, axis=0)
    return out.reshape(lead + out.shape[1:])


#: Model evaluations per batch of the aperture quadrature (~100 MB of temporaries).
_CHUNK_EVALS = 500_000


def _aperture_integral(model, wi, wo, half_angle_rad, nodes):
    n_r, n_psi = nodes
    x, w = np.polynomial.legendre.leggauss(n_r)
    r = 0.5 * half_angle_rad * (x + 1.0)
    w_r = 0.5 * half_angle_rad * w * np.sin(r)
    psi = (np.arange(n_psi) + 0.5) * (2.0 * np.pi / n_psi)
    w_psi = 2.0 * np.pi / n_psi
    wo = np.asarray(wo, dtype=float)
    # an orthonormal frame (t, b) around each ωo
    helper = np.where(np.abs(wo[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    t = np.cross(wo, helper)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    b = np.cross(wo, t)
    ring = np.cos(psi)[:, None] * t[..., None, None, :] + np.sin(psi)[:, None] * b[..., None, None, :]  # (..., 1, P, 3)
    dirs = np.cos(r)[:, None, None] * wo[..., None, None, :] + np.sin(r)[:, None, None] * ring  # (..., R, P, 3)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    f = model.eval(np.asarray(wi, dtype=float)[..., None, None, :], dirs)
    weights = w_r[:, None] * w_psi * np.ones(n_psi)
    if f.ndim > weights.ndim + wo.ndim - 1:  # channel axis
        return np.einsum("...rpc,rp->...c", f, weights)
    return np.einsum("...rp,rp->...", f, weights)


def photocurrent_a(model, geometry: Geometry, cell: PhotocellModel, phi_i, theta_i, phi_o, theta_o,
                   irradiance_w_m2) -> np.ndarray:
    """Noise-free photocurrent [A] (signal + dark) for configurations in degrees (vectorized).

    ``irradiance_w_m2`` is E⊥, the irradiance normal to the beam (0 with the light off).
    A model with channels is reduced to their mean (a photocell has one spectral band).
    """
    wi = directions(phi_i, theta_i)
    wo = directions(phi_o, theta_o)
    integral = aperture_integral(model, wi, wo, geometry.detector_half_angle_rad, cell.aperture_nodes)
    if getattr(model, "channels", None) is not None:
        integral = integral.mean(axis=-1)
    cos_i = np.clip(wi[..., 2], 0.0, None)
    # closer than min_separation the detector head stands in the beam: the sample is dark
    lit = separation_deg(phi_i, theta_i, phi_o, theta_o) >= geometry.min_separation_deg
    power_w = cell.view_area_m2 * np.asarray(irradiance_w_m2, dtype=float) * np.where(lit, cos_i, 0.0) * integral
    return cell.responsivity_a_per_w * power_w + cell.dark_current_a


def noisy_current_a(mean_a, cell: PhotocellModel, seed: int | np.ndarray, phi_i, theta_i, phi_o, theta_o,
                    index=0) -> np.ndarray:
    """The current [A] with shot and read noise keyed by (seed, configuration, repeat index)."""
    mean_a = np.asarray(mean_a, dtype=float)
    h = configuration_hash(seed, phi_i, theta_i, phi_o, theta_o, index)
    shot_sigma = np.sqrt(ELEMENTARY_CHARGE_C * np.abs(mean_a) / cell.integration_s)
    return mean_a + shot_sigma * normals(h, 0) + cell.read_noise_a * normals(h, 1)


def meter_reading_a(current_a, range_a: float | None = None):
    """What the meter shows for a current: its range (auto: the smallest that holds it) and
    resolution (range / 200,000).

    Returns
    -------
    reading_a, range_a : ndarray
    over_range : ndarray of bool
        True where the current exceeds the (top or fixed) range: the meter reports overflow.
    """
    value = np.asarray(current_a, dtype=float)
    ranges = np.asarray(RANGES_A)
    if range_a is None:
        idx = np.searchsorted(ranges, np.abs(value), side="left")
        over = idx >= len(ranges)
        rng = ranges[np.minimum(idx, len(ranges) - 1)]
    else:
        rng = np.full(value.shape, range_a)
        over = np.abs(value) > range_a
    step = rng / COUNTS_PER_RANGE
    return np.round(value / step) * step, rng, over


def noisy_reading_a(mean_a, cell: PhotocellModel, seed: int, phi_i, theta_i, phi_o, theta_o, index=0):
    """:func:`noisy_current_a` as the meter shows it (:func:`meter_reading_a`)."""
    return meter_reading_a(noisy_current_a(mean_a, cell, seed, phi_i, theta_i, phi_o, theta_o, index), cell.range_a)
