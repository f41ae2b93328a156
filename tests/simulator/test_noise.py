"""Counter-based noise (simulator/noise.py): splitmix64 against an independent pure-Python one and its
published first value, uniforms and normals with the right statistics, and keys that depend only on
the seed, the configuration and the repeat."""

from __future__ import annotations

import numpy as np
import pytest

from simulator.noise import KEY_RESOLUTION_DEG, angle_key, configuration_hash, hash_keys, normals, uniforms

MASK = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def splitmix64_mix(z: int) -> int:
    """The finaliser of Steele et al.'s splitmix64, on Python integers."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def reference_hash(*keys: int) -> int:
    h = 0
    for k in keys:
        h = splitmix64_mix((h + GOLDEN + (k & MASK)) & MASK)  # an int64 key as its two's complement
    return h


def test_one_key_of_zero_is_splitmix64_s_first_output_for_seed_zero():
    assert int(hash_keys(0)) == 0xE220A8397B1DCDAF


@pytest.mark.parametrize("keys", [(1,), (2**62, -1), (-5, 7, 123456789012), (0, 0, 0, 0, 0, 0)])
def test_the_vectorized_hash_is_splitmix64_chained_over_the_keys(keys):
    assert int(hash_keys(*keys)) == reference_hash(*keys)


def test_the_hash_is_order_sensitive_and_broadcasts():
    assert hash_keys(1, 2) != hash_keys(2, 1)
    seeds, repeats = np.array([3, 4]).reshape(2, 1), np.arange(5)
    h = hash_keys(seeds, repeats)
    assert h.dtype == np.uint64 and h.shape == (2, 5)
    assert [[int(x) for x in row] for row in h] == [[reference_hash(s, r) for r in range(5)] for s in (3, 4)]
    assert len(set(h.ravel().tolist())) == 10


def test_uniforms_and_normals_have_their_distributions_statistics():
    n = 200_000
    h = hash_keys(np.arange(n))
    u = uniforms(h, 0)
    assert u.dtype == np.float64 and np.all((u > 0.0) & (u < 1.0))  # log(u) of Box–Muller stays finite
    # the mean and variance of n uniforms: standard errors sqrt(1/12n) and sqrt(1/180n); bounds at 6 of them
    assert abs(u.mean() - 0.5) < 6 * np.sqrt(1 / (12 * n))
    assert abs(u.var() - 1 / 12) < 6 * np.sqrt(1 / (180 * n))
    counts = np.histogram(u, bins=20, range=(0, 1))[0]
    assert np.all(np.abs(counts - n / 20) < 6 * np.sqrt(n / 20))
    z = normals(h, 0)
    assert np.all(np.isfinite(z))
    assert abs(z.mean()) < 6 / np.sqrt(n) and abs(z.var() - 1) < 6 * np.sqrt(2 / n)
    assert abs(np.mean(np.abs(z) < 1.0) - 0.682689492) < 6 * np.sqrt(0.2167 / n)
    # streams are independent: the next stream's uniforms are uncorrelated with these
    assert abs(np.corrcoef(u, uniforms(h, 1))[0, 1]) < 6 / np.sqrt(n)
    assert abs(np.corrcoef(z, normals(h, 1))[0, 1]) < 6 / np.sqrt(n)


def test_angle_keys_wrap_at_360_and_resolve_a_microdegree():
    assert angle_key(0.0) == angle_key(360.0) == angle_key(-360.0) == angle_key(720.0)
    assert angle_key(-90.0) == angle_key(270.0)
    assert angle_key(360.0 - 1e-9) == angle_key(0.0)  # within half a resolution of 360: the same key as 0
    assert angle_key(30.0) == angle_key(30.0 + 0.4 * KEY_RESOLUTION_DEG)
    assert angle_key(30.0) != angle_key(30.0 + KEY_RESOLUTION_DEG)
    keys = angle_key(np.array([0.0, 359.9999, 180.0]))
    assert keys.dtype == np.int64 and np.all((keys >= 0) & (keys < round(360 / KEY_RESOLUTION_DEG)))


def test_a_reading_s_key_depends_on_seed_configuration_and_repeat_only():
    base = dict(seed=7, phi_i=10.0, theta_i=30.0, phi_o=190.0, theta_o=45.0, index=0)

    def key(**change):
        args = {**base, **change}
        return int(configuration_hash(args.pop("seed"), **args))

    assert key() == key() == key(phi_i=370.0, phi_o=-170.0)  # the same directions
    changed = [key(seed=8), key(phi_i=10.001), key(theta_i=31.0), key(phi_o=191.0), key(theta_o=44.0), key(index=1)]
    assert len({key(), *changed}) == 7
    # vectorized over a dry run's configurations: the same keys as one by one
    phi = np.array([0.0, 10.0, 20.0, 30.0])
    h = configuration_hash(7, phi, 30.0, phi + 180.0, 45.0, np.arange(4))
    assert [int(x) for x in h] == [key(phi_i=p, phi_o=p + 180.0, index=i) for i, p in enumerate(phi)]
