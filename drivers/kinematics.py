"""Joint angles <-> the BRDF configuration (φi, θi, φo, θo), and which configurations a rig
can reach.

All angles here are degrees (joint angles are what the rig file and the servos speak).
Directions are in the sample's frame (normal +z, φ measured from the sample's x axis);
ωi points to the light, ωo to the detector.

Kinematics
----------
``two-arm``
    The light arm carries the light: light_azimuth = φi, light_zenith = θi. The detector
    arm: detector_azimuth = φo, detector_zenith = θo. The sample does not move.
``rotating-sample``
    The light is fixed in azimuth (at the lab's azimuth 0) and only tilts: light_zenith = θi.
    The sample turns about its normal by sample_rotation = ρ, so a lab azimuth a is the
    sample azimuth a − ρ: φi = −ρ and φo = detector_azimuth − ρ.

A negative zenith joint angle swings an arm through the pole: zenith −θ at azimuth a is the
direction θ at azimuth a + 180. Azimuths are equivalent modulo 360. The inverse map
therefore has several solutions; :func:`solve_joints` picks the one within the soft limits
that is nearest to a preferred (e.g. the current) position.
"""

from __future__ import annotations

from typing import Callable, Iterator, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from .rig_geometry import KINEMATICS_JOINTS, CollisionRule, Geometry  # CollisionRule: re-exported

#: Why a configuration is not measured, by code (0 = feasible). The planner counts these.
REASONS = ("feasible", "max-zenith", "joint-limits", "occlusion", "collision")
FEASIBLE, MAX_ZENITH, JOINT_LIMITS, OCCLUSION, COLLISION = range(len(REASONS))

_WRAPS = (-360.0, 0.0, 360.0)


def wrap_deg(a: ArrayLike) -> np.ndarray:
    """Angle in (−180, 180]."""
    a = np.asarray(a, dtype=float)
    return 180.0 - np.mod(180.0 - a, 360.0)


def _arm(azimuth: ArrayLike, zenith: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, zenith) of an arm with a possibly negative zenith joint -> direction angles."""
    azimuth, zenith = np.asarray(azimuth, dtype=float), np.asarray(zenith, dtype=float)
    return wrap_deg(np.where(zenith < 0, azimuth + 180.0, azimuth)), np.abs(zenith)


def joints_to_angles(kinematics: str,
                     joints: Mapping[str, float | np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(φi, θi, φo, θo) [deg] of joint positions (arrays broadcast); φ wrapped to (−180, 180]."""
    if kinematics == "two-arm":
        phi_i, theta_i = _arm(joints["light_azimuth"], joints["light_zenith"])
        phi_o, theta_o = _arm(joints["detector_azimuth"], joints["detector_zenith"])
        return phi_i, theta_i, phi_o, theta_o
    if kinematics == "rotating-sample":
        rho = np.asarray(joints["sample_rotation"], dtype=float)
        light_az, theta_i = _arm(0.0, joints["light_zenith"])
        det_az, theta_o = _arm(joints["detector_azimuth"], joints["detector_zenith"])
        return wrap_deg(light_az - rho), theta_i, wrap_deg(det_az - rho), theta_o
    raise ValueError(f"unknown kinematics {kinematics!r} (expected one of {', '.join(KINEMATICS_JOINTS)})")


def _arm_candidates(azimuth: np.ndarray, zenith: np.ndarray, allow_flip: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joint solutions (azimuth, zenith) for one arm: the 360° wraps, and the pole flip."""
    out = [(azimuth + w, zenith) for w in _WRAPS]
    if allow_flip:
        out += [(wrap_deg(azimuth + 180.0) + w, -zenith) for w in _WRAPS]
    return out


def _pick(candidates: Sequence[Mapping[str, np.ndarray]], limits: Mapping[str, tuple[float, float]],
          prefer: Mapping[str, float],
          reject: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None
          ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per element, the valid candidate nearest to ``prefer``; returns (joints, ok).

    ``reject(joints) -> bool array`` marks candidates that are not allowed (collisions)."""
    names = list(candidates[0])
    best = {n: np.full(np.shape(candidates[0][names[0]]), np.nan) for n in names}
    best_cost = np.full(best[names[0]].shape, np.inf)
    for cand in candidates:
        ok = np.ones(best_cost.shape, dtype=bool)
        cost = np.zeros(best_cost.shape)
        for n in names:
            lo, hi = limits[n]
            v = np.broadcast_to(cand[n], best_cost.shape)
            ok &= (v >= lo - 1e-9) & (v <= hi + 1e-9)
            cost = cost + np.abs(v - prefer.get(n, 0.5 * (lo + hi)))
        if reject is not None:
            ok &= ~np.asarray(reject({n: np.broadcast_to(cand[n], best_cost.shape) for n in names}), dtype=bool)
        better = ok & (cost < best_cost)
        best_cost = np.where(better, cost, best_cost)
        for n in names:
            best[n] = np.where(better, np.broadcast_to(cand[n], best_cost.shape), best[n])
    return best, np.isfinite(best_cost)


def _full_candidates(kinematics: str, phi_i: np.ndarray, theta_i: np.ndarray, phi_o: np.ndarray, theta_o: np.ndarray,
                     flip: Mapping[str, bool]) -> Iterator[dict[str, np.ndarray]]:
    """Every joint solution of both arms together (for choosing around collision boxes)."""
    if kinematics == "two-arm":
        for la, lz in _arm_candidates(phi_i, theta_i, flip["light_zenith"]):
            for da, dz in _arm_candidates(phi_o, theta_o, flip["detector_zenith"]):
                yield {"light_azimuth": la, "light_zenith": lz, "detector_azimuth": da, "detector_zenith": dz}
        return
    rhos = [(wrap_deg(-phi_i) + w, theta_i) for w in _WRAPS]
    if flip["light_zenith"]:
        rhos += [(wrap_deg(180.0 - phi_i) + w, -theta_i) for w in _WRAPS]
    for rho, lz in rhos:
        for da, dz in _arm_candidates(wrap_deg(phi_o + rho), theta_o, flip["detector_zenith"]):
            yield {"sample_rotation": rho, "light_zenith": lz, "detector_azimuth": da, "detector_zenith": dz}


def solve_joints(kinematics: str, phi_i: ArrayLike, theta_i: ArrayLike, phi_o: ArrayLike, theta_o: ArrayLike,
                 limits: Mapping[str, tuple[float, float]], prefer: Mapping[str, float] | None = None,
                 collisions: Sequence[CollisionRule] = ()) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Joint positions [deg] that put the light at (φi, θi) and the detector at (φo, θo).

    Parameters
    ----------
    limits : {joint: (min_deg, max_deg)}
        Soft limits; only solutions inside them are returned.
    prefer : {joint: deg}, optional
        Among valid solutions, the one with the smallest total joint travel from here
        (default: the middle of each joint's range).

    Returns
    -------
    joints : {joint: ndarray}
        NaN where no solution lies within the limits.
    reachable : ndarray of bool
    """
    prefer = dict(prefer or {})
    phi_i, theta_i, phi_o, theta_o = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                                           for a in (phi_i, theta_i, phi_o, theta_o)))
    flip = {j: limits[j][0] < 0 for j in ("light_zenith", "detector_zenith")}
    if collisions and kinematics in KINEMATICS_JOINTS:
        # both arms together: a solution that collides must not hide one that does not
        def reject(joints: Mapping[str, np.ndarray]) -> np.ndarray:
            hit = np.zeros(np.shape(phi_i), dtype=bool)
            for rule in collisions:
                hit |= np.asarray(rule.hits(joints), dtype=bool)
            return hit

        return _pick(list(_full_candidates(kinematics, phi_i, theta_i, phi_o, theta_o, flip)), limits, prefer, reject)
    if kinematics == "two-arm":
        light, ok_l = _pick([{"light_azimuth": a, "light_zenith": z}
                             for a, z in _arm_candidates(phi_i, theta_i, flip["light_zenith"])], limits, prefer)
        det, ok_d = _pick([{"detector_azimuth": a, "detector_zenith": z}
                           for a, z in _arm_candidates(phi_o, theta_o, flip["detector_zenith"])], limits, prefer)
        return {**light, **det}, ok_l & ok_d
    if kinematics == "rotating-sample":
        # light at lab azimuth 0 (zenith +θi) or 180 (zenith −θi): ρ = light_az − φi
        rho_cands = [{"sample_rotation": wrap_deg(-phi_i) + w, "light_zenith": theta_i} for w in _WRAPS]
        if flip["light_zenith"]:
            rho_cands += [{"sample_rotation": wrap_deg(180.0 - phi_i) + w, "light_zenith": -theta_i} for w in _WRAPS]
        light, ok_l = _pick(rho_cands, limits, prefer)
        rho = np.where(ok_l, light["sample_rotation"], 0.0)
        det, ok_d = _pick([{"detector_azimuth": a, "detector_zenith": z}
                           for a, z in _arm_candidates(wrap_deg(phi_o + rho), theta_o, flip["detector_zenith"])],
                          limits, prefer)
        return {**light, **det}, ok_l & ok_d
    raise ValueError(f"unknown kinematics {kinematics!r} (expected one of {', '.join(KINEMATICS_JOINTS)})")


def directions(phi_deg: ArrayLike, theta_deg: ArrayLike) -> np.ndarray:
    """Unit vectors (..., 3) in the sample frame from azimuth and zenith in degrees."""
    phi, theta = np.radians(phi_deg), np.radians(theta_deg)
    s = np.sin(theta)
    return np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi), np.cos(theta)), axis=-1)


def detector_arm_azimuth_deg(kinematics: str, joints: Mapping[str, float]) -> float | None:
    """The detector arm's azimuth joint in the sample's frame [deg] (what turns a camera on
    the arm about its optical axis): detector_azimuth, less sample_rotation on a
    rotating-sample rig. None where ``joints`` do not say (a row without them)."""
    try:
        a = float(joints["detector_azimuth"])
        return a - float(joints["sample_rotation"]) if kinematics == "rotating-sample" else a
    except KeyError:
        return None


def detector_camera(phi_deg: float, theta_deg: float, distance_m: float,
                    arm_azimuth_deg: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The pose of a camera on the detector arm, aimed at the sample centre from the direction
    (φ, θ) at ``distance_m``: (R (3, 3), C (3,)) with x_c = R (X − C) in the sample frame
    (OpenCV's camera axes: x right, y down, z forward).

    The camera rides the arm rigidly: its image x axis is the arm's zenith axis, horizontal
    and square to the arm's plane, (−sin a, cos a, 0) for an arm whose azimuth joint stands at
    a in the sample's frame (``arm_azimuth_deg``; default φ: an arm that reaches (φ, θ) with a
    positive zenith joint). Off the normal that is ``simulator.render.look_at``'s camera
    (up = the normal, the sample's far edge at the image top); through the normal it is
    continuous, so on the normal (θ = 0, where look_at cannot tell the roll) the camera keeps
    its arm's azimuth, and an arm swung through the pole (a negative zenith joint, so a = φ +
    180) sees the image upside down. On a rotating-sample rig a is detector_azimuth −
    sample_rotation (:func:`detector_arm_azimuth_deg`): turning the sample under a camera on
    the normal turns the image.
    """
    d = directions(phi_deg, theta_deg)
    f = -d
    a = np.radians(phi_deg if arm_azimuth_deg is None else arm_azimuth_deg)
    x = np.array([-np.sin(a), np.cos(a), 0.0])
    x = x - (x @ f) * f  # the arm's measured azimuth may differ from φ by the servos' resolution
    norm = np.linalg.norm(x)
    if not norm > 1e-9:
        raise ValueError(f"detector camera at ({phi_deg:g}, {theta_deg:g}) deg: the arm azimuth {np.degrees(a):g} deg "
                         "is square to the arm's direction; it cannot carry the camera there")
    x = x / norm
    return np.stack([x, np.cross(f, x), f]), d * float(distance_m)


def separation_deg(phi_i: ArrayLike, theta_i: ArrayLike, phi_o: ArrayLike, theta_o: ArrayLike) -> np.ndarray:
    """Angle [deg] between ωi and ωo (2·atan2(|a − b|, |a + b|): exact near 0 and 180)."""
    a, b = directions(phi_i, theta_i), directions(phi_o, theta_o)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1)))


def classify(kinematics: str, geometry: Geometry, limits: Mapping[str, tuple[float, float]],
             phi_i: ArrayLike, theta_i: ArrayLike, phi_o: ArrayLike, theta_o: ArrayLike,
             prefer: Mapping[str, float] | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Whether the rig can measure each configuration, and with which joints.

    Returns
    -------
    reason : ndarray of int
        Index into :data:`REASONS` (0 = feasible); the first failing check in the order
        max-zenith, joint-limits, occlusion, collision.
    joints : {joint: ndarray}
        The chosen joint solution (NaN where none is within the limits).
    """
    phi_i, theta_i, phi_o, theta_o = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                                           for a in (phi_i, theta_i, phi_o, theta_o)))
    joints, reachable = solve_joints(kinematics, phi_i, theta_i, phi_o, theta_o, limits, prefer)
    reason = np.zeros(phi_i.shape, dtype=np.int8)
    if geometry.collisions:
        # the nearest solution may collide where another does not: choose among the clear ones
        clear, clear_ok = solve_joints(kinematics, phi_i, theta_i, phi_o, theta_o, limits, prefer, geometry.collisions)
        joints = {k: np.where(clear_ok, clear[k], v) for k, v in joints.items()}
        reason = np.where(reachable & ~clear_ok, COLLISION, reason)
    reason = np.where(separation_deg(phi_i, theta_i, phi_o, theta_o) < geometry.min_separation_deg, OCCLUSION, reason)
    reason = np.where(~reachable, JOINT_LIMITS, reason)
    too_low = (theta_i > geometry.max_zenith_deg) | (theta_o > geometry.max_zenith_deg)
    reason = np.where(too_low, MAX_ZENITH, reason)
    return reason.astype(np.int8), joints
