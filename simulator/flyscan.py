"""Continuous ("fly") scans in the simulator: the arms' trajectory, the time-integrated
readings along it, and the vectorized fast path for studies.

A fly scan runs one :class:`drivers.fly.FlySegment` as one move while the photocell's meter
takes readings back to back on its own timer (``read_buffered``). Reading k integrates over
its window [t_b + k·Δt, t_b + k·Δt + T_int] (t_b the buffer's start, Δt the interval, T_int
the integration time) while the arms move, so its mean photocurrent is the time average

    Ī_k = (1/T_int) ∫_window I(q(t), t) dt,
    I(q, t) = R · A_view · E⊥(t) cos θi(q) · ∫_aperture f_r(ωi(q), ω) dω + I_dark,

q(t) the joints along the trajectory (:class:`Trajectory`), E⊥(t) the lamp's irradiance
at that instant (its drift and warm-up). The time integral is Gauss–Legendre with n nodes
per window (:func:`node_count`): n follows from how far the light and detector directions
sweep during the window against the finest angular scale of the signal (the BRDF's lobe or
the aperture, whichever is wider: the aperture has already averaged anything narrower), so
a slow window costs two aperture integrals and a fast one through a narrow lobe more. The
nodes' aperture integrals are one :func:`simulator.photocell.photocurrent_a` call per
batch, at an aperture order chosen the same way (:func:`aperture_nodes`: a lobe much wider
than the aperture needs a few nodes, not the photocell's 12 × 24), which is what makes 10⁵
readings take seconds; the quadrature errs by less than :data:`NODE_TOLERANCE` relative
either way, so a still fly reading and a stop-and-go :meth:`~SimulatedPhotocell.read` agree
far below the noise.

Two discontinuities are not split at: a window that crosses the detector head's shadow
(``min_separation_deg``) or the horizon integrates a step with n nodes (an error of order
1/n of the step's share of the window: such readings mix lit and dark and are no
measurement anyway).

Noise is that of a stop-and-go reading of the same integration time and mean current —
shot noise σ² = q Ī / T_int and read noise σ_r — drawn from the counter-based generator
(:mod:`simulator.noise`) keyed by (tag, sample seed, the segment's start and end
configurations, its lead joint's velocity and acceleration, the buffer's start after the
move's start in µs, reading index): a re-run of
the same segment with the same timing reads the same numbers, another segment other numbers,
and nothing depends on what was simulated before. Then the meter's ranging
(:func:`simulator.photocell.meter_reading_a`).

One function, :func:`_readings`, does all of it for both the simulated devices
(:meth:`simulator.devices.SimulatedPhotocell.read_buffered`, one segment at a time) and the
fast path :func:`simulate_segments` (all readings of many segments in one call), so the two
give the same numbers bit for bit (``tests/simulator/test_flyscan.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Mapping, Sequence

import numpy as np

from drivers.fly import HELD_DEG, FlySegment
from drivers.kinematics import directions, joints_to_angles
from drivers.motion import trapezoid_corners, trapezoid_position, trapezoid_time_s
from processing.smear import path_moments

from .noise import angle_key, hash_keys, normals
from .photocell import ELEMENTARY_CHARGE_C, PhotocellModel, meter_reading_a, photocurrent_a

__all__ = ["Trajectory", "FlyReadings", "simulate_segments", "node_count", "feature_scale_deg",
           "ROUND_TRIP_S", "MAX_NODES", "NODE_TOLERANCE"]

#: Default period [s] of a simulated position stream read back to back: one Sync Read of
#: Moving..Present Position of four servos at 1 Mbaud (request, four status packets, the
#: servos' return delay and the USB adapter's latency) takes about 5 ms on the real bus.
ROUND_TRIP_S = 0.005
#: Most Gauss–Legendre nodes per window (a window sweeping many lobe widths is a design
#: error the smear model cannot undo anyway).
MAX_NODES = 32
#: The relative quadrature error :func:`node_count` and :func:`aperture_nodes` aim at: far
#: below the shot noise of any reading the meter resolves (the relative shot noise
#: √(q/(I·T)) is 2e-5 at 3 nA and 0.1 s; the meter's resolution 5e-6 of its range).
NODE_TOLERANCE = 1e-8
#: Relative tolerance for per-axis profiles to count as proportional to the travel.
PROPORTIONAL_RTOL = 1e-9
_FLY_TAG = 0x466C7953  # "FlyS": fly readings' noise never coincides with stop-and-go keys


def _fraction(t_rel, length, v, a):
    """s(t) of a segment: :meth:`FlySegment.fraction`'s arithmetic, vectorized over segments."""
    return trapezoid_position(t_rel, length, v, a) / length


class Trajectory:
    """The arms' motion after a ``start_move``: every named joint from ``start_deg`` to
    ``end_deg``, started at ``t0_s`` on the world's clock.

    When the moving joints' profile velocities and accelerations are proportional to their
    travel (as :meth:`FlySegment.velocities_deg_s` gives them), the motion *is* a
    :class:`FlySegment` — the straight joint-space path, all arriving together — and
    ``segment`` holds it, with ``fraction`` the path fraction s(t). Otherwise (e.g. one
    velocity for all axes of unequal travel, which is what the servos would do with it) each
    joint runs its own trapezoid from :mod:`drivers.motion`, the path is not straight,
    ``segment`` is None and ``fraction`` is the lead joint's (the one travelling furthest).

    ``stop(t)`` freezes the motion at ``t``: positions at later times are those at ``t``.
    """

    def __init__(self, start_deg: Mapping[str, float], end_deg: Mapping[str, float],
                 velocity_deg_s: Mapping[str, float], acceleration_deg_s2: Mapping[str, float], t0_s: float):
        self.names = list(end_deg)
        self.start = {k: float(start_deg[k]) for k in self.names}
        self.end = {k: float(end_deg[k]) for k in self.names}
        self.velocity_deg_s = {k: float(velocity_deg_s[k]) for k in self.names}
        self.acceleration_deg_s2 = {k: float(acceleration_deg_s2[k]) for k in self.names}
        self.t0_s = float(t0_s)
        self.t_stop_s: float | None = None
        delta = {k: self.end[k] - self.start[k] for k in self.names}
        self.moving = [k for k in self.names if abs(delta[k]) > HELD_DEG]
        self.segment: FlySegment | None = None
        if not self.moving:
            self.lead, self.duration_s = None, 0.0
            return
        self.lead = max(self.moving, key=lambda k: abs(delta[k]))
        L, vl, al = abs(delta[self.lead]), self.velocity_deg_s[self.lead], self.acceleration_deg_s2[self.lead]
        proportional = all(
            math.isclose(self.velocity_deg_s[k], vl * abs(delta[k]) / L, rel_tol=PROPORTIONAL_RTOL)
            and math.isclose(self.acceleration_deg_s2[k], al * abs(delta[k]) / L, rel_tol=PROPORTIONAL_RTOL)
            for k in self.moving)
        if proportional:
            self.segment = FlySegment(self.start, self.end, vl, al)
            self.duration_s = self.segment.duration_s
        else:
            self.duration_s = max(float(trapezoid_time_s(delta[k], self.velocity_deg_s[k], self.acceleration_deg_s2[k]))
                                  for k in self.moving)

    @property
    def t_end_s(self) -> float:
        """When the arms stand still: arrival, or the stop."""
        end = self.t0_s + self.duration_s
        return end if self.t_stop_s is None else min(end, self.t_stop_s)

    def stop(self, t_s: float) -> None:
        if self.t_stop_s is None or t_s < self.t_stop_s:
            self.t_stop_s = float(t_s)

    def _rel(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        if self.t_stop_s is not None:
            t = np.minimum(t, self.t_stop_s)
        return t - self.t0_s

    def fraction(self, t_s) -> np.ndarray:
        """Path fraction s ∈ [0, 1] at clock time ``t_s`` (vectorized; 0 before the start)."""
        if self.lead is None:
            return np.ones_like(np.asarray(t_s, dtype=float))
        rel = self._rel(t_s)
        if self.segment is not None:
            s = self.segment
            return _fraction(rel, s.length_deg, s.velocity_deg_s, s.acceleration_deg_s2)
        k = self.lead
        d = self.end[k] - self.start[k]
        return trapezoid_position(rel, d, self.velocity_deg_s[k], self.acceleration_deg_s2[k]) / d

    def positions_deg(self, t_s) -> dict[str, np.ndarray]:
        """Every named joint's position [deg, encoder frame] at clock time ``t_s`` (vectorized)."""
        rel = self._rel(t_s)
        if self.segment is not None:
            s = self.fraction(t_s)
            return {k: self.start[k] + (self.end[k] - self.start[k]) * s for k in self.names}
        return {k: self.start[k] + trapezoid_position(rel, self.end[k] - self.start[k], self.velocity_deg_s[k],
                                                      self.acceleration_deg_s2[k]) for k in self.names}


def feature_scale_deg(model, half_angle_rad: float) -> float:
    """The finest angular scale [deg] of the BRDF the readings see, for :func:`node_count`
    and :func:`aperture_nodes`.

    The lobe's width where the model says it: Cook–Torrance and the other microfacet models
    the RMS slope m (their reflected lobe is √2·m wide — m is taken, a factor √2 on the
    safe side); Phong 1/√n; Lambert a radian. A lobe narrower than the aperture is still the
    scale in time: the aperture-averaged signal of a sweep across it rises and falls over
    the lobe's width at the aperture's edges. A model that says nothing gets the aperture's
    half angle (a guess; the convergence tests cover the models the simulator ships).
    """
    params = getattr(model, "_params", None) or {}
    if "roughness" in params:
        return math.degrees(float(np.min(params["roughness"])))
    if "exponent" in params:
        return math.degrees(1.0 / math.sqrt(max(float(np.max(params["exponent"])), 1e-12)))
    if "albedo" in params and len(params) == 1:
        return math.degrees(1.0)
    return math.degrees(half_angle_rad)


def node_count(sweep_deg, scale_deg: float, moving=None) -> np.ndarray:
    """Gauss–Legendre nodes per window, from the angle swept during it (vectorized).

    With x = sweep/scale, an n-node rule on a lobe of width ``scale`` errs by about
    (x/2)^(2n)/(2n)! relative (its error term is the 2n-th derivative, which grows as
    (2n)!^½/scale^(2n) for a Gaussian; the bound here is a few times larger); n is the
    smallest with that below :data:`NODE_TOLERANCE`, at least 2 for a moving window (the
    curvature of the motion itself) and 1 for a still one (the lamp drifts linearly over a
    window: the midpoint is exact), at most :data:`MAX_NODES`.
    """
    half = 0.5 * np.asarray(sweep_deg, dtype=float) / float(scale_deg)
    moving = half > 0 if moving is None else np.asarray(moving, dtype=bool)
    n = np.where(moving, 2, 1)
    for m in range(1, MAX_NODES + 1):  # the first m whose estimate is small enough
        err = np.exp(2 * m * np.log(np.maximum(half, 1e-300)) - math.lgamma(2 * m + 1))
        n = np.where((err > NODE_TOLERANCE) & (n <= m), m + 1, n)
    return np.minimum(n, MAX_NODES)


def aperture_nodes(scale_deg: float, half_angle_rad: float, most: tuple[int, int]) -> tuple[int, int]:
    """The aperture quadrature's (radial, angular) order for fly readings.

    Across the aperture (half angle α) the BRDF varies on the lobe's scale ℓ
    (:func:`feature_scale_deg`); with x = α/ℓ the radial Gauss–Legendre rule of n_r nodes
    errs by about x^(2 n_r)/(2 n_r)! and the angular trapezoid of n_ψ nodes (exact for the
    harmonics below n_ψ) by x^(n_ψ)/n_ψ!. Each is the smallest below :data:`NODE_TOLERANCE`
    (n_ψ even, at least 4: the gradient and the curvature exactly), capped at the photocell's
    own order ``most`` (what a stop-and-go reading uses). A 0.4° aperture on a 14° lobe
    needs (2, 4) — 8 evaluations instead of 288, the fast path's speed — and a lobe no wider
    than the aperture the full order.
    """
    x = math.degrees(half_angle_rad) / float(scale_deg)
    if x <= 0:
        return 1, 4
    n_r = next((n for n in range(1, most[0])
                if 2 * n * math.log(x) - math.lgamma(2 * n + 1) < math.log(NODE_TOLERANCE)),
               most[0])
    n_psi = next((n for n in range(4, most[1], 2) if n * math.log(x) - math.lgamma(n + 1) < math.log(NODE_TOLERANCE)),
                 most[1])
    return min(n_r, most[0]), min(n_psi, most[1])


def _angle_between_deg(a, b) -> np.ndarray:
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1)))


@dataclass(frozen=True)
class _Paths:
    """Per reading, how its joints move: ``positions(t, rows)`` for times shaped (k,) or
    (k, m) of the readings ``rows`` (None: all n readings)."""

    positions: Callable[..., dict[str, np.ndarray]]  # t (k, ...), rows (k,) or None -> {joint: array (k, ...)}
    fraction: Callable[..., np.ndarray]  # t (k, ...), rows (k,) or None -> s (k, ...)
    kinks: Callable[[np.ndarray], np.ndarray]  # t_a (n,) -> clock times (n, K) where the acceleration jumps
    # t (k,), rows (k,) -> bool (k,): a piece with s(t) quadratic
    accelerating: Callable[[np.ndarray, np.ndarray], np.ndarray]


def _segment_paths(segments: Sequence[FlySegment], seg_index: np.ndarray, t0: np.ndarray,
                   held: Mapping[str, float]) -> _Paths:
    """The paths of readings on straight segments (``seg_index`` into ``segments``, each
    started at ``t0[seg_index]``): :meth:`FlySegment.positions_deg`'s arithmetic."""
    names = list(dict.fromkeys(k for s in segments for k in s.start_deg))
    L = np.array([s.length_deg for s in segments])[seg_index]
    v = np.array([s.velocity_deg_s for s in segments], dtype=float)[seg_index]
    a = np.array([s.acceleration_deg_s2 for s in segments], dtype=float)[seg_index]
    t_start = np.asarray(t0, dtype=float)[seg_index]
    start, delta = {}, {}
    for k in names:
        s0 = np.array([float(s.start_deg[k]) if k in s.start_deg else float(held[k]) for s in segments])
        s1 = np.array([float(s.end_deg[k]) if k in s.end_deg else float(held[k]) for s in segments])
        start[k], delta[k] = s0[seg_index], (s1 - s0)[seg_index]
    others = {k: float(v_) for k, v_ in held.items() if k not in start}

    def expand(x, t, rows):
        x = x if rows is None else x[rows]
        return x.reshape(x.shape + (1,) * (t.ndim - 1))

    def fraction(t, rows=None):
        t = np.asarray(t, dtype=float)
        return _fraction(t - expand(t_start, t, rows), expand(L, t, rows), expand(v, t, rows), expand(a, t, rows))

    def positions(t, rows=None):
        t = np.asarray(t, dtype=float)
        s = fraction(t, rows)
        out = {k: expand(start[k], t, rows) + expand(delta[k], t, rows) * s for k in names}
        out.update({k: np.full(t.shape, x) for k, x in others.items()})
        return out

    t_acc, T, _ = trapezoid_corners(L, v, a)  # as trapezoid_position has it

    def kinks(t_a):
        return np.stack([t_start + t_acc, t_start + (T - t_acc), t_start + T], axis=1)

    def accelerating(t, rows):
        rel = t - t_start[rows]
        return (rel < t_acc[rows]) | ((rel > T[rows] - t_acc[rows]) & (rel < T[rows]))

    return _Paths(positions, fraction, kinks, accelerating)


def _trajectory_paths(trajectory: Trajectory, held: Mapping[str, float]) -> _Paths:
    """The paths of readings along one (possibly not straight) simulated trajectory."""
    if trajectory.segment is not None and trajectory.t_stop_s is None:
        return _segment_paths([trajectory.segment], np.zeros(1, dtype=np.int64), np.array([trajectory.t0_s]), held)
    others = {k: float(v) for k, v in held.items() if k not in trajectory.names}

    def positions(t, rows=None):
        t = np.asarray(t, dtype=float)
        out = {k: np.broadcast_to(p, t.shape).copy() for k, p in trajectory.positions_deg(t).items()}
        out.update({k: np.full(t.shape, x) for k, x in others.items()})
        return out

    corners, spans = [trajectory.t_end_s], []
    for k in trajectory.moving:
        d = abs(trajectory.end[k] - trajectory.start[k])
        v, a = trajectory.velocity_deg_s[k], trajectory.acceleration_deg_s2[k]
        t_acc, T = (float(x) for x in trapezoid_corners(d, v, a)[:2])
        t0 = trajectory.t0_s
        corners += [t0 + t_acc, t0 + (T - t_acc), t0 + T]
        spans += [(t0, t0 + t_acc), (t0 + (T - t_acc), t0 + T)]
    times = np.array(corners)

    def accelerating(t, rows):
        t = np.asarray(t, dtype=float)
        hit = np.zeros(t.shape, dtype=bool)
        for lo, hi in spans:
            hit |= (t > lo) & (t < hi)
        return hit & (t < trajectory.t_end_s)

    return _Paths(positions, lambda t, rows=None: np.asarray(trajectory.fraction(t), dtype=float),
                  lambda t_a: np.broadcast_to(times, (len(t_a), len(times))), accelerating)


def _physical(positions: dict, axes, true_zero: Mapping[str, float]) -> dict:
    """Encoder-frame joints -> where the joints physically stand (World.physical_joints_deg)."""
    return {n: v - (axes[n].zero_offset_deg - true_zero[n]) if n in true_zero else v for n, v in positions.items()}


@dataclass(frozen=True)
class FlyReadings:
    """The readings of fly segments, one row per reading (:func:`simulate_segments`).

    Attributes
    ----------
    segment, index : ndarray of int (n,)
        The segment each reading belongs to, and its index within that segment's buffer.
    t_start_s, t_end_s : ndarray (n,)
        The integration window on the world's clock [s].
    s : ndarray (n, 3)
        Path fraction at the window's start, centre (in time) and end.
    joints_deg : dict of str to ndarray (n, 3)
        Encoder-frame joint positions at start, centre and end.
    angles_deg : ndarray (n, 3, 4)
        (φi, θi, φo, θo) of the arms' physical positions at start, centre and end.
    mean_a : ndarray (n,)
        Noise-free mean photocurrent over the window [A].
    sigma_a : ndarray (n,)
        The noise's standard deviation, √(q Ī/T_int + σ_r²) [A] (before the meter's
        resolution, range/200 000).
    current_a : ndarray (n,)
        The noisy current as the meter shows it (ranged and rounded) [A].
    range_a : ndarray (n,)
    over_range : ndarray of bool (n,)
        Where the meter would report overflow (the devices path raises there).
    nodes : ndarray of int (n,)
        Gauss–Legendre nodes used for the window (per piece; twice that in a ramp).
    s_centroid, s_variance : ndarray (n,)
        The window's time-weighted centroid and variance of s, exactly along the motion
        (:func:`processing.smear.path_moments`): what :func:`processing.smear.desmear`
        takes as ``moments`` and the configuration each reading is assigned.
    """

    segment: np.ndarray
    index: np.ndarray
    t_start_s: np.ndarray
    t_end_s: np.ndarray
    s: np.ndarray
    joints_deg: dict
    angles_deg: np.ndarray
    mean_a: np.ndarray
    sigma_a: np.ndarray
    current_a: np.ndarray
    range_a: np.ndarray
    over_range: np.ndarray
    nodes: np.ndarray
    s_centroid: np.ndarray
    s_variance: np.ndarray

    def __len__(self) -> int:
        return len(self.segment)


def _angles(kinematics, positions, axes, true_zero) -> np.ndarray:
    a = joints_to_angles(kinematics, _physical(positions, axes, true_zero))
    shape = np.broadcast_shapes(*(np.shape(x) for x in a))
    return np.stack([np.broadcast_to(np.asarray(x, dtype=float), shape) for x in a], axis=-1)


#: Convergence studies only (tests): force the time nodes per window and the aperture order.
_FORCE: dict = {}


def _window_means(model, geometry, cell: PhotocellModel, kinematics, axes, true_zero, paths: _Paths,
                  t_a: np.ndarray, irradiance, moving: np.ndarray):
    """Positions at window start/centre/end, node counts and the mean photocurrent of each
    window (module notes). ``irradiance(t)`` is E⊥ [W/m²] at clock times ``t``."""
    T = cell.integration_s
    t3 = t_a[:, None] + np.array([0.0, 0.5 * T, T])[None, :]  # start, centre, end
    joints3 = paths.positions(t3)
    ang3 = _angles(kinematics, joints3, axes, true_zero)  # (n, 3, 4)
    wi, wo = directions(ang3[..., 0], ang3[..., 1]), directions(ang3[..., 2], ang3[..., 3])
    sweep = (_angle_between_deg(wi[:, 0], wi[:, 1]) + _angle_between_deg(wi[:, 1], wi[:, 2])
             + _angle_between_deg(wo[:, 0], wo[:, 1]) + _angle_between_deg(wo[:, 1], wo[:, 2]))
    scale = feature_scale_deg(model, geometry.detector_half_angle_rad)
    nodes = node_count(sweep, scale, moving & (sweep > 0))
    cell = replace(cell, aperture_nodes=aperture_nodes(scale, geometry.detector_half_angle_rad, cell.aperture_nodes))
    if _FORCE:
        nodes = np.full(len(t_a), _FORCE.get("nodes", 0)) if "nodes" in _FORCE else nodes
        cell = replace(cell, aperture_nodes=_FORCE.get("aperture", cell.aperture_nodes))
    # The window in pieces between the instants the acceleration jumps (the trapezoid's
    # corners, an arrival): s(t) is only C¹ there, which Gauss–Legendre across the corner
    # would integrate to 1e-6, not 1e-8. Each piece gets the window's node count, twice
    # that where the arms accelerate: s(t) is quadratic there, so a term of order k in s is
    # of degree 2k in t, and n nodes integrate degree 2n − 1.
    t_b = t3[:, 2]
    inside = np.clip(np.asarray(paths.kinks(t_a), dtype=float), t_a[:, None], t_b[:, None])
    bounds = np.concatenate([t_a[:, None], np.sort(inside, axis=1), t_b[:, None]], axis=1)
    mean = np.zeros(len(t_a))
    for q in range(bounds.shape[1] - 1):  # piece by piece, in order: the same additions whatever the batch
        lo, hi = bounds[:, q], bounds[:, q + 1]
        rows = np.flatnonzero(hi > lo)
        per = nodes[rows] * np.where(paths.accelerating(0.5 * (lo[rows] + hi[rows]), rows), 2, 1)
        for m in np.unique(per):
            sel = rows[per == m]
            x, w = np.polynomial.legendre.leggauss(int(m))
            half = 0.5 * (hi[sel] - lo[sel])
            tn = lo[sel][:, None] + half[:, None] * (x[None, :] + 1.0)  # (k, m)
            ang = _angles(kinematics, paths.positions(tn, sel), axes, true_zero)
            current = photocurrent_a(model, geometry, cell, ang[..., 0].ravel(), ang[..., 1].ravel(),
                                     ang[..., 2].ravel(), ang[..., 3].ravel(),
                                     np.asarray(irradiance(tn), dtype=float).ravel()).reshape(tn.shape)
            acc = (0.5 * w[0]) * current[:, 0]
            for j in range(1, int(m)):  # a fixed order of additions: the same bits whatever the batch
                acc = acc + (0.5 * w[j]) * current[:, j]
            mean[sel] = mean[sel] + ((hi[sel] - lo[sel]) / T) * acc
    return t3, joints3, ang3, nodes, mean


def _readings(model, geometry, cell: PhotocellModel, kinematics, axes, true_zero, paths: _Paths,
              t_a, irradiance, moving, noise_key) -> FlyReadings:
    """The one computation behind read_buffered and simulate_segments (module notes);
    ``noise_key`` the readings' noise hashes (:func:`segment_noise_hash`, or the stop-and-go
    key for still arms)."""
    t3, joints3, ang3, nodes, mean = _window_means(model, geometry, cell, kinematics, axes, true_zero, paths,
                                                   t_a, irradiance, moving)
    h = noise_key
    shot = np.sqrt(ELEMENTARY_CHARGE_C * np.abs(mean) / cell.integration_s)
    current = mean + shot * normals(h, 0) + cell.read_noise_a * normals(h, 1)  # as noisy_current_a
    value, rng, over = meter_reading_a(current, cell.range_a)
    sigma = np.sqrt(shot**2 + cell.read_noise_a**2)
    centroid, variance = path_moments(paths.fraction, t3[:, 0], t3[:, 2], paths.kinks(t_a))
    return FlyReadings(s_centroid=centroid, s_variance=variance, segment=np.zeros(len(t_a), dtype=np.int64),
                       index=np.arange(len(t_a)),
                       t_start_s=t3[:, 0],
                       t_end_s=t3[:, 2], s=np.asarray(paths.fraction(t3), dtype=float), joints_deg=joints3,
                       angles_deg=ang3, mean_a=mean, sigma_a=sigma, current_a=np.asarray(value, dtype=float),
                       range_a=np.asarray(rng, dtype=float), over_range=np.asarray(over, dtype=bool), nodes=nodes)


def segment_noise_hash(seed, start_angles, end_angles, profile, offset_s, index) -> np.ndarray:
    """The noise key of fly reading ``index`` of a segment (module notes), vectorized:
    ``start_angles``/``end_angles`` (n, 4) the segment's end configurations [deg],
    ``profile`` (n, 2) the lead joint's velocity and acceleration (keyed in 1e-6 units),
    ``offset_s`` the buffer's start after the move's start [s] (keyed in µs)."""
    sa, ea = np.asarray(start_angles, dtype=float), np.asarray(end_angles, dtype=float)
    keys = [angle_key(sa[..., j]) for j in range(4)] + [angle_key(ea[..., j]) for j in range(4)]
    prof = np.round(np.asarray(profile, dtype=float) * 1e6).astype(np.int64)
    offset_us = np.round(np.asarray(offset_s, dtype=float) * 1e6).astype(np.int64)
    return hash_keys(_FLY_TAG, seed, *keys, prof[..., 0], prof[..., 1], offset_us, index)


def lamp_irradiance(lamp, geometry, light_on, since_s):
    """E⊥(t) [W/m²] of the world's lamp at clock times t (World.irradiance_w_m2, vectorized)."""
    if not light_on:
        return lambda t: np.zeros(np.shape(t))
    d2 = geometry.light_distance_m**2
    return lambda t: lamp.intensity(np.asarray(t, dtype=float), since_s) / d2


def segment_readings(world, cell: PhotocellModel, segments: Sequence[FlySegment], seg_index, t_move_s, t_buffer_s,
                     t_a, index, moving, held, light_on: bool, since_s: float, model=None, seed=None) -> FlyReadings:
    """Readings ``index`` (windows starting at ``t_a``) of ``segments[seg_index]``, started
    at ``t_move_s`` (per segment), their buffers at ``t_buffer_s`` (per segment)."""
    seg_index = np.asarray(seg_index, dtype=np.int64)
    model = world.sample.model if model is None else model
    seed = world.sample.seed if seed is None else seed
    paths = _segment_paths(segments, seg_index, np.asarray(t_move_s, dtype=float), held)
    # the segments' end configurations, for the noise key
    ends = _Ends(world, segments, held)
    t_move, t_buf = np.asarray(t_move_s, dtype=float), np.asarray(t_buffer_s, dtype=float)
    profile = np.array([[s.velocity_deg_s, s.acceleration_deg_s2] for s in segments], dtype=float)
    h = segment_noise_hash(seed, ends.start[seg_index], ends.end[seg_index], profile[seg_index],
                           (t_buf - t_move)[seg_index], index)
    out = _readings(model, world.geometry, cell, world.kinematics, world.axes, world.true_zero_offset_deg, paths,
                    np.asarray(t_a, dtype=float), lamp_irradiance(world.lamp, world.geometry, light_on, since_s),
                    np.asarray(moving, dtype=bool), h)
    return _with(out, segment=seg_index, index=np.asarray(index, dtype=np.int64))


class _Ends:
    """The (physical) configurations at the start and end of each path (``starts``/``ends``:
    one joint mapping per path; joints they do not name stand at ``held``)."""

    def __init__(self, world, segments, held, starts=None, ends=None):
        starts = [s.start_deg for s in segments] if starts is None else starts
        ends = [s.end_deg for s in segments] if ends is None else ends
        names = list(dict.fromkeys([k for s in starts for k in s] + list(held)))

        def at(maps):
            j = {k: np.array([float(m[k]) if k in m else float(held[k]) for m in maps]) for k in names}
            return _angles(world.kinematics, j, world.axes, world.true_zero_offset_deg)

        self.start, self.end = at(starts), at(ends)


def trajectory_readings(world, cell: PhotocellModel, trajectory: Trajectory | None, t_buffer_s: float, count: int,
                        interval_s: float, still_key=None) -> FlyReadings:
    """The buffered readings of the simulated photocell (SimulatedPhotocell.read_buffered).

    Along a straight trajectory that has not been stopped this is exactly
    :func:`simulate_segments` for one segment (the same function, so the same bits). Along
    a stopped or non-straight one the same physics on its own path. With ``trajectory``
    None (the arms still) the windows are at the world's present joints and ``still_key``
    (the stop-and-go keys of those readings) gives the noise.
    """
    index = np.arange(int(count))
    t_buf = np.array([float(t_buffer_s)])
    t_a = buffer_window_starts(t_buf[np.zeros(len(index), dtype=np.int64)], index, interval_s)
    held = {k: float(v) for k, v in world.joints.items()}
    since = world.light_on_since_s
    irr = lamp_irradiance(world.lamp, world.geometry, world.light_on, since)
    sample = world.sample
    if trajectory is None:
        const = dict(held)
        paths = _Paths(lambda t, rows=None: {k: np.full(np.shape(t), x) for k, x in const.items()},
                       lambda t, rows=None: np.ones(np.shape(t)), lambda t_a: np.zeros((len(t_a), 0)),
                       lambda t, rows: np.zeros(np.shape(t), dtype=bool))
        return _readings(sample.model, world.geometry, cell, world.kinematics, world.axes, world.true_zero_offset_deg,
                         paths, t_a, irr, np.zeros(len(t_a), dtype=bool), still_key)
    moving = np.ones(len(t_a), dtype=bool)
    if trajectory.segment is not None and trajectory.t_stop_s is None:
        return segment_readings(world, cell, [trajectory.segment], np.zeros(len(index), dtype=np.int64),
                                np.array([trajectory.t0_s]), t_buf, t_a, index, moving, held, world.light_on, since,
                                model=sample.model, seed=sample.seed)
    ends = _Ends(world, [], held, [trajectory.start], [trajectory.end])
    zero = np.zeros(len(index), dtype=np.int64)
    lead = trajectory.lead
    assert lead is not None  # the world keeps moving trajectories only (SimulatedAxisGroup.start_move)
    profile = np.array([[trajectory.velocity_deg_s[lead], trajectory.acceleration_deg_s2[lead]]])[zero]
    h = segment_noise_hash(sample.seed, ends.start[zero], ends.end[zero], profile, t_buf[0] - trajectory.t0_s, index)
    return _readings(sample.model, world.geometry, cell, world.kinematics, world.axes, world.true_zero_offset_deg,
                     _trajectory_paths(trajectory, held), t_a, irr, moving, h)


def _with(r: FlyReadings, **changes) -> FlyReadings:
    return replace(r, **changes)


def simulate_segments(world, cell: PhotocellModel, segments: Sequence[FlySegment], t_start_s, count, interval_s: float,
                      *, t_buffer_s=None, light_on_since_s: float | None = None) -> FlyReadings:
    """The fly readings of many segments at once: what ``start_move`` of each segment at
    ``t_start_s`` followed by ``read_buffered(count, interval_s)`` at ``t_buffer_s`` reads on
    the simulated devices (module notes), vectorized over every reading.

    Parameters
    ----------
    world : simulator.devices.World
        The sample, geometry, lamp, kinematics and zero offsets (e.g.
        :func:`simulator.bench.simulated_world`); joints a segment does not name stand where
        ``world.joints`` has them. The world is not changed.
    cell : simulator.photocell.PhotocellModel
        The photocell (its integration time is the window).
    segments : sequence of FlySegment
    t_start_s : float or array (segments,)
        Each segment's move start on the world's clock [s].
    count : int or array of int (segments,)
        Readings per segment (>= 1).
    interval_s : float
        Reading period (>= the integration time).
    t_buffer_s : float or array (segments,), optional
        Each buffer's start [s]; default ``t_start_s`` (the readings start with the move).
    light_on_since_s : float, optional
        When the lamp was switched on (its warm-up); default the world's.

    Returns
    -------
    FlyReadings
        One row per reading, segment by segment (over-range readings flagged, not raised).
    """
    segments = list(segments)
    if not segments:
        raise ValueError("simulate_segments: no segments")
    n_seg = len(segments)
    counts = np.broadcast_to(np.asarray(count), (n_seg,)).astype(np.int64)
    if np.any(counts < 1):
        raise ValueError(f"simulate_segments: count must be >= 1 per segment, got {counts.min()}")
    _check_interval(interval_s, cell.integration_s, "simulate_segments")
    t_move = np.broadcast_to(np.asarray(t_start_s, dtype=float), (n_seg,)).copy()
    t_buf = (t_move.copy() if t_buffer_s is None
             else np.broadcast_to(np.asarray(t_buffer_s, dtype=float), (n_seg,)).copy())
    seg_index = np.repeat(np.arange(n_seg), counts)
    first = np.cumsum(counts) - counts
    index = np.arange(int(counts.sum())) - np.repeat(first, counts)
    t_a = buffer_window_starts(t_buf[seg_index], index, interval_s)
    since = world.light_on_since_s if light_on_since_s is None else float(light_on_since_s)
    held = {k: float(v) for k, v in world.joints.items()}
    return segment_readings(world, cell, segments, seg_index, t_move, t_buf, t_a, index, np.ones(len(t_a), dtype=bool),
                            held, True, since)


def buffer_window_starts(t_buffer_s, index, interval_s: float) -> np.ndarray:
    """Window starts of a buffer's readings: t_b + k·Δt (one formula for both paths)."""
    return np.asarray(t_buffer_s, dtype=float) + np.asarray(index, dtype=float) * float(interval_s)


def _check_interval(interval_s: float, integration_s: float, where: str) -> None:
    if not (math.isfinite(interval_s) and interval_s > 0):
        raise ValueError(f"{where}: interval_s {interval_s!r} must be a positive number of seconds")
    if interval_s < integration_s * (1 - 1e-9):
        raise ValueError(f"{where}: interval {interval_s:g} s is shorter than the integration time {integration_s:g} s "
                         "(readings cannot overlap)")
