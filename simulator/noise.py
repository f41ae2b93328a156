"""Counter-based, order-independent random numbers for simulated sensors.

A reading's noise must depend only on (seed, configuration, repeat index) — not on what was
measured before — so that an interrupted and resumed campaign yields exactly the samples of
an uninterrupted one, and a vectorized dry run the samples of a one-by-one run. A
per-element hash (splitmix64, Steele et al. 2014) of those integers gives the uniforms;
Box–Muller turns them into normals. Vectorized: no Generator per reading.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)

#: Configuration angles are keyed at this resolution [deg]; closer configurations share noise.
KEY_RESOLUTION_DEG = 1e-6


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def hash_keys(*keys) -> np.ndarray:
    """A 64-bit hash (uint64 array) of integer key arrays (broadcast), order-sensitive."""
    with np.errstate(over="ignore"):  # wrap-around multiplication is the point
        h = np.zeros(np.broadcast_shapes(*(np.shape(k) for k in keys)), dtype=np.uint64)
        for k in keys:
            h = _mix(h + _GOLDEN + np.asarray(k).astype(np.int64).astype(np.uint64))
        return h


def angle_key(angle_deg) -> np.ndarray:
    """Integer key of an angle: rounded to :data:`KEY_RESOLUTION_DEG`, wrapped to [0, 360)."""
    a = np.mod(np.asarray(angle_deg, dtype=float), 360.0)
    return np.round(a / KEY_RESOLUTION_DEG).astype(np.int64) % int(round(360.0 / KEY_RESOLUTION_DEG))


def uniforms(h: np.ndarray, stream: int) -> np.ndarray:
    """Uniform (0, 1) doubles from a key hash and a stream number."""
    with np.errstate(over="ignore"):
        z = _mix(h + np.uint64(stream) * _GOLDEN)
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)


def normals(h: np.ndarray, stream: int) -> np.ndarray:
    """Standard normal deviates from a key hash (streams 2·stream and 2·stream + 1)."""
    u1 = uniforms(h, 2 * stream)
    u2 = uniforms(h, 2 * stream + 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def configuration_hash(seed: int | np.ndarray, phi_i, theta_i, phi_o, theta_o, index=0) -> np.ndarray:
    """The noise key of a reading: seed, the configuration [deg] and the repeat index."""
    return hash_keys(seed, angle_key(phi_i), angle_key(theta_i), angle_key(phi_o), angle_key(theta_o), index)
