"""The motion model shared by the drivers, the simulator and the planner.

Each axis follows a trapezoidal velocity profile (accelerate at a_max, cruise at v_max,
decelerate at a_max) — a triangle when the move is too short to reach v_max. Axes move
simultaneously, so a move lasts as long as its slowest axis, plus a settle time. One model,
so that a dry run's duration is the real bench's: :func:`trapezoid_corners` is the one
statement of the trapezoid, which the Dynamixel driver uses in its register units too
(:mod:`drivers.dynamixel.units`).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike


def trapezoid_time_s(distance: ArrayLike, v_max: ArrayLike, a_max: ArrayLike) -> np.ndarray:
    """Duration [s] of a rest-to-rest move over ``distance`` (same unit as v_max·s), vectorized.

    t = 2·√(d/a) when d < v²/a (triangle), else d/v + v/a.
    """
    d = np.abs(np.asarray(distance, dtype=float))
    v = np.asarray(v_max, dtype=float)
    a = np.asarray(a_max, dtype=float)
    triangle = d < v * v / a
    return np.where(triangle, 2.0 * np.sqrt(d / a), d / v + v / a)


def trapezoid_corners(distance: ArrayLike, v_max: ArrayLike,
                      a_max: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corners of a rest-to-rest move over ``distance``, vectorized: ``(t_acc, t_total,
    v_peak)`` — the acceleration ends at ``t_acc`` [s], the deceleration starts at ``t_total −
    t_acc`` and ends the move at ``t_total`` (:func:`trapezoid_time_s`), and ``v_peak`` is the
    velocity between (v_max, or less in a triangle)."""
    d = np.abs(np.asarray(distance, dtype=float))
    v = np.asarray(v_max, dtype=float)
    a = np.asarray(a_max, dtype=float)
    v_peak = np.minimum(v, np.sqrt(d * a))  # a triangle peaks below v_max
    return v_peak / a, trapezoid_time_s(d, v, a), v_peak


def trapezoid_position(t: ArrayLike, distance: ArrayLike, v_max: ArrayLike, a_max: ArrayLike) -> np.ndarray:
    """Distance covered [same unit] at time ``t`` [s] after the start of the move (vectorized).

    Clamped to the full distance after the move ends; the sign follows ``distance``.
    """
    t = np.asarray(t, dtype=float)
    d_signed = np.asarray(distance, dtype=float)
    d = np.abs(d_signed)
    a = np.asarray(a_max, dtype=float)
    t_acc, t_total, v_peak = trapezoid_corners(d, v_max, a)
    t_c = np.clip(t, 0.0, t_total)
    accel = 0.5 * a * t_c**2
    cruise = 0.5 * a * t_acc**2 + v_peak * (t_c - t_acc)
    tail = t_total - t_c
    decel = d - 0.5 * a * tail**2
    s = np.where(t_c <= t_acc, accel, np.where(t_c <= t_total - t_acc, cruise, decel))
    return np.sign(d_signed) * np.minimum(s, d)


def move_time_s(start_deg: Mapping[str, ArrayLike], target_deg: Mapping[str, ArrayLike],
                v_max_deg_s: Mapping[str, float], a_max_deg_s2: Mapping[str, float],
                settle_s: float = 0.0) -> float | np.ndarray:
    """Duration [s] of a simultaneous move of several axes: the slowest axis, plus ``settle_s``.

    Values may be arrays (vectorized over many moves); axes missing from ``target_deg`` stay.
    """
    slowest: float | np.ndarray = 0.0
    for axis, target in target_deg.items():
        t = trapezoid_time_s(np.asarray(target) - np.asarray(start_deg[axis]), v_max_deg_s[axis], a_max_deg_s2[axis])
        slowest = np.maximum(slowest, t)
    return slowest + settle_s
