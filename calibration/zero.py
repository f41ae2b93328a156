"""Arm zero offsets from specular peaks on a mirror.

What a joint's zero offset error does: the rig file says the motor reads zero at joint angle
z_cfg, in truth it is z_true, so a joint commanded to q physically stands at q + Δ with
Δ = z_true − z_cfg; the encoder cannot see Δ, only the optics can. The corrected rig file has
zero_offset_deg = z_cfg + Δ.

Observable. A mirror reflects the light direction ℓ about its normal n: the reading peaks
where the detector direction is r = 2(n·ℓ)n − ℓ. Each **station** holds the light (two-arm:
light_azimuth, light_zenith; rotating-sample: sample_rotation, light_zenith) and scans the
detector around the nominal specular position: a detector_zenith scan (a great circle; its
peak is where the circle passes closest to r) and then, at that zenith, a detector_azimuth
scan (a small circle; peak at r's azimuth). Each peak is one equation in
Δ(light_zenith), Δ(detector_azimuth), Δ(detector_zenith) and the mirror's tilt (tx, ty)
(its normal ∝ (tx, ty, 1) in the lab frame of the azimuth axes; a rotating stage turns it).
In the plane of incidence, with σ = ±1 for an arm's azimuth joint near the plane's 0 or 180°
and ν the mirror's tilt in that plane: z_D,peak = σ_D (2ν − σ_L (z_L + Δz_L)) − Δz_D. So

* both zenith joints positive (arms on opposite sides, σ_Lσ_D = −1) give only
  Δz_L − Δz_D and ν: both arms off by the same amount still meet at the peak;
* one arm through the pole (negative zenith joint: the same direction reached the other way,
  σ_Lσ_D = +1) gives the sum: either arm may do it (the light's flip is used when the
  detector cannot);
* the light at a second azimuth 180° away (two-arm) or the sample turned by 180°
  (rotating-sample) reverses the tilt relative to the arms: it separates from Δz_L;
* azimuth scans at both light azimuths separate Δ(detector_azimuth) from the tilt's other
  component.

:func:`plan_stations` picks stations within the limits and collision rules and checks from
the Jacobian at zero, before anything moves, that they determine every parameter; an error
names the combination that stays unknown and what would fix it.

Fixed by convention: a rotation of everything about the vertical changes no reading, so the
zero of light_azimuth (two-arm) or sample_rotation (rotating-sample) is left as it is: it
*defines* φ = 0, and the detector_azimuth correction is relative to it (φo − φi is right
either way). The zenith zeros are referred to the azimuth axis (the lab vertical); the
mirror's tilt from that axis is fitted and reported (it is the mirror's mounting, not the
rig's). With ``fit_tilt=False`` the mirror is taken as level — for rigs whose light (or
stage) cannot turn by 180°; a tilted mirror then shows as a residual RMS far above the
peak precision.

Assumed: the azimuth axes coincide and the arms point at the sample centre (the model has no
other parameters; a residual RMS well above the peak precision says it does not hold). The
peak of a microfacet lobe sits slightly off the mirror direction (the BRDF's 1/cos θo and
Fresnel factors lean it outwards by ≈ σ² tan θo, σ the lobe's width in rad: 0.004° at
θo = 20°, 0.01° at 40° for the simulated mirror's 0.8° lobe); a real mirror's lobe is the
source's image, narrower and symmetric. Every scan runs towards increasing joint angles from
a point ``approach_deg`` before its start, so gear backlash is the same in every reading (and
is folded into the offsets). Peak positions are the servos' read-back angles.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from drivers.kinematics import wrap_deg
from drivers.rig import RigConfig

from .files import CalibrationError

log = logging.getLogger(__name__)

FITTED_JOINTS = ("light_zenith", "detector_azimuth", "detector_zenith")
FIXED_BY_CONVENTION = {"two-arm": "light_azimuth", "rotating-sample": "sample_rotation"}
PARAMETERS = FITTED_JOINTS + ("mirror_tilt_x", "mirror_tilt_y")
#: Smallest singular value of the scaled Jacobian, relative to the largest, for the stations
#: to determine every parameter (float64 round-off is ~1e-16; real degeneracies give ~1e-17).
OBSERVABLE_RCOND = 1e-6
#: Residual RMS [deg] above which the fit is reported as not matching the model.
MAX_RESIDUAL_DEG = 0.02
#: Gauss–Newton stops once no parameter moves by more than this [rad] in a step (the
#: convergence is quadratic: what is left after such a step is far smaller), or after 20 steps.
STEP_TOLERANCE_RAD = 1e-13


@dataclass(frozen=True)
class ZeroSettings:
    """How the peaks are scanned.

    zeniths_deg : light zenith angles of the stations, deg (each > step, < the limits).
    window_deg : half-width of a scan, deg of arc on the sky (azimuth scans are widened by
        1/sin θ in joint degrees).
    step_deg : scan step, deg of arc (a few steps across the lobe's width).
    fraction : points above this fraction of the peak enter the log-parabola fit.
    max_recentre : scans re-centred on the maximum when the peak lies beyond a window.
    fit_tilt : fit the mirror's tilt (else: the mirror is level).
    approach_deg : each scan starts with a move from this far below its first point.
    readings : readings averaged per point.
    move_timeout_s, read_timeout_s : per move and per reading, s.
    """

    zeniths_deg: tuple[float, ...] = (20.0, 40.0)
    window_deg: float = 3.0
    step_deg: float = 0.2
    fraction: float = 0.2
    max_recentre: int = 3
    fit_tilt: bool = True
    approach_deg: float = 1.0
    readings: int = 1
    move_timeout_s: float = 120.0
    read_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if not self.zeniths_deg or any(not 5.0 <= z < 90.0 for z in self.zeniths_deg):
            raise ValueError(f"zero calibration: zeniths_deg {self.zeniths_deg!r} must be angles in [5, 90) deg")
        for key in ("window_deg", "step_deg", "move_timeout_s", "read_timeout_s"):
            if not getattr(self, key) > 0:
                raise ValueError(f"zero calibration: {key} {getattr(self, key)!r} must be > 0")
        if self.window_deg < 3 * self.step_deg:
            raise ValueError(f"zero calibration: window_deg {self.window_deg:g} "
                             f"must be >= 3 x step_deg {self.step_deg:g}")
        if self.approach_deg < 0 or self.readings < 1 or self.max_recentre < 0:
            raise ValueError("zero calibration: approach_deg >= 0, readings >= 1 and max_recentre >= 0 expected")


@dataclass(frozen=True)
class Station:
    """Where the light (and sample) joints are held while the detector scans the peak.

    Attributes
    ----------
    label : str
    held : {joint: deg}
        light_azimuth (or sample_rotation) and light_zenith, commanded joint angles.
    detector_azimuth_deg, detector_zenith_deg : float
        The nominal (uncalibrated) specular position of the detector, joint angles.
    scans : tuple of str
        The scans that fit the limits: "detector_zenith" (always first) and "detector_azimuth".
    """

    label: str
    held: Mapping[str, float]
    detector_azimuth_deg: float
    detector_zenith_deg: float
    scans: tuple[str, ...] = ("detector_zenith", "detector_azimuth")


@dataclass(frozen=True)
class PeakMeasurement:
    """One scan's outcome.

    Attributes
    ----------
    station : Station
    scanned : {"detector_zenith", "detector_azimuth"}
    held_deg : float
        The other detector joint during the scan (read back), deg.
    peak_deg : float
        The peak of the readings, commanded-frame joint angle, deg.
    width_deg : float
        The fitted Gaussian σ of the peak, joint deg.
    positions_deg, readings : array (N,)
        The scan: read-back joint angles [deg] and detector readings (its unit).
    held_joints_deg : {joint: deg}, optional
        Read-back positions of the station's held joints (default: their targets).
    """

    station: Station
    scanned: str
    held_deg: float
    peak_deg: float
    width_deg: float
    positions_deg: np.ndarray | None = field(repr=False, default=None)
    readings: np.ndarray | None = field(repr=False, default=None)
    held_joints_deg: Mapping[str, float] | None = None

    def held_joint_deg(self, name: str) -> float:
        return float((self.held_joints_deg or self.station.held)[name])


@dataclass(frozen=True)
class ZeroFit:
    """The least-squares solution.

    Attributes
    ----------
    kinematics : str
    offsets_deg : {joint: deg}
        Δ = physical − commanded joint angle; 0 for the joint fixed by convention.
    std_deg : {joint: deg}
        One-sigma uncertainties (from the residual scatter; NaN without redundancy).
    mirror_tilt_deg, mirror_tilt_std_deg : (float, float)
        The mirror normal ∝ (tx, ty, 1) in the frame of the azimuth axes (rotating-sample:
        of the stage at sample_rotation 0) with (tx, ty) = radians(mirror_tilt_deg): the
        normal's slopes, for sub-degree tilts the tilt angles towards +x and +y.
    residuals_deg : array (M,)
        Measured − modelled peaks, deg of arc (azimuth residuals times sin θ).
    fit_tilt : bool
    """

    kinematics: str
    offsets_deg: dict[str, float]
    std_deg: dict[str, float]
    mirror_tilt_deg: tuple[float, float]
    mirror_tilt_std_deg: tuple[float, float]
    residuals_deg: np.ndarray
    fit_tilt: bool

    @property
    def residual_rms_deg(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_deg**2)))

    @property
    def fixed_joint(self) -> str:
        return FIXED_BY_CONVENTION[self.kinematics]


# -- the model ------------------------------------------------------------------------------------
def _direction(az, zen):
    s = np.sin(zen)
    return np.stack([s * np.cos(az), s * np.sin(az), np.cos(zen)], axis=-1)


def _model_peaks(params: np.ndarray, kinematics: str, rows: dict[str, np.ndarray]) -> np.ndarray:
    """Where each scan's peak should be (commanded joint angle, rad). ``params`` in rad:
    Δ light_zenith, Δ detector_azimuth, Δ detector_zenith, tilt x, tilt y."""
    dzl, dad, dzd, tx, ty = params
    n = np.array([tx, ty, 1.0]) / np.sqrt(tx * tx + ty * ty + 1.0)
    if kinematics == "two-arm":
        light = _direction(rows["light_azimuth"], rows["light_zenith"] + dzl)
        normal = np.broadcast_to(n, light.shape)
    else:  # the light's lab azimuth is 0; the stage turns the mirror by sample_rotation
        light = _direction(np.zeros_like(rows["light_zenith"]), rows["light_zenith"] + dzl)
        rho = rows["sample_rotation"]
        c, s = np.cos(rho), np.sin(rho)
        normal = np.stack([c * n[0] - s * n[1], s * n[0] + c * n[1], np.full_like(rho, n[2])], axis=-1)
    r = 2.0 * np.sum(normal * light, axis=-1, keepdims=True) * normal - light
    held = rows["held"]
    # zenith scan at azimuth a: the great circle's point nearest r
    a = held + dad
    z_peak = np.arctan2(r[:, 0] * np.cos(a) + r[:, 1] * np.sin(a), r[:, 2]) - dzd
    # azimuth scan at zenith z: r's azimuth (the far side of the pole for a negative zenith)
    z = held + dzd
    a_peak = np.arctan2(r[:, 1], r[:, 0]) + np.where(z < 0, np.pi, 0.0) - dad
    a_peak = rows["peak"] + np.mod(a_peak - rows["peak"] + np.pi, 2 * np.pi) - np.pi  # the turn nearest
    return np.where(rows["scanned_is_zenith"], z_peak, a_peak)


def _residuals(params: np.ndarray, kinematics: str, rows: dict[str, np.ndarray]) -> np.ndarray:
    """Measured − modelled peak of every scan, rad of arc (azimuths times sin θ)."""
    res = rows["peak"] - _model_peaks(params, kinematics, rows)
    arc = np.where(rows["scanned_is_zenith"], 1.0, np.abs(np.sin(rows["held"] + params[2])))
    return res * arc


def predict_peaks_deg(kinematics: str, measurements: Sequence[PeakMeasurement], offsets_deg: Mapping[str, float],
                      mirror_tilt_deg: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Where the model puts the peaks of these scans (commanded joint angle, deg) for given
    offsets Δ = physical − commanded [deg] and mirror tilt [deg]; azimuths on the turn
    nearest each measured peak."""
    params = np.radians([offsets_deg.get(j, 0.0) for j in FITTED_JOINTS] + list(mirror_tilt_deg))
    return np.degrees(_model_peaks(params, kinematics, _rows(kinematics, measurements)))


def _rows(kinematics: str, measurements: Sequence[PeakMeasurement]) -> dict[str, np.ndarray]:
    held_names = ("light_azimuth", "light_zenith") if kinematics == "two-arm" else ("sample_rotation", "light_zenith")
    rows = {name: np.radians([m.held_joint_deg(name) for m in measurements]) for name in held_names}
    rows["scanned_is_zenith"] = np.array([m.scanned == "detector_zenith" for m in measurements])
    rows["held"] = np.radians([m.held_deg for m in measurements])
    rows["peak"] = np.radians([m.peak_deg for m in measurements])
    return rows


def _jacobian(params, kinematics, rows, free) -> np.ndarray:
    # central differences: the model is smooth and cheap; 1e-7 rad balances truncation and round-off
    h = 1e-7
    cols = []
    for j in free:
        d = np.zeros(5)
        d[j] = h
        cols.append((_residuals(params + d, kinematics, rows) - _residuals(params - d, kinematics, rows)) / (2 * h))
    return np.stack(cols, axis=1)


def _unobservable(jac: np.ndarray, free: Sequence[int]) -> str | None:
    s, vt = np.linalg.svd(jac, full_matrices=False)[1:]
    if jac.shape[0] >= jac.shape[1] and s[-1] > OBSERVABLE_RCOND * s[0]:
        return None
    null = vt[-1]
    combo = " + ".join(f"{v:.2f}·{PARAMETERS[j]}" for v, j in zip(null, free) if abs(v) > 0.05)
    return combo or "every parameter"


def check_observable(kinematics: str, stations: Sequence[Station], fit_tilt: bool) -> None:
    """Raise :class:`CalibrationError` unless the stations' peaks determine every parameter."""
    measurements = []
    for st in stations:
        nominal = {"detector_zenith": (st.detector_azimuth_deg, st.detector_zenith_deg),
                   "detector_azimuth": (st.detector_zenith_deg, st.detector_azimuth_deg)}
        measurements += [PeakMeasurement(st, scan, *nominal[scan], 0.0) for scan in st.scans]
    free = list(range(5 if fit_tilt else 3))
    if not measurements:
        raise CalibrationError("zero calibration: no station fits the rig's limits and collision rules")
    combo = _unobservable(_jacobian(np.zeros(5), kinematics, _rows(kinematics, measurements), free), free)
    if combo is not None:
        hints = []
        if "light_zenith" in combo and "detector_zenith" in combo:
            hints.append("a common zenith offset of both arms needs peaks with the two zenith joints of opposite "
                         "signs: allow negative zeniths on one arm")
        if "mirror_tilt" in combo:
            hints.append("the mirror tilt needs the light azimuth (or sample rotation) at two values 180 deg apart, "
                         "or take the mirror as level: --level-mirror")
        hint = f" ({'; '.join(hints)})" if hints else ""
        raise CalibrationError(f"zero calibration: the {len(stations)} stations that fit the rig cannot determine "
                               f"{combo}{hint}")


def fit_offsets(kinematics: str, measurements: Sequence[PeakMeasurement], fit_tilt: bool = True) -> ZeroFit:
    """Least-squares offsets (Gauss–Newton on the exact reflection model) from peaks."""
    if kinematics not in FIXED_BY_CONVENTION:
        raise ValueError(f"zero calibration: unknown kinematics {kinematics!r}")
    rows = _rows(kinematics, measurements)
    free = list(range(5 if fit_tilt else 3))
    params = np.zeros(5)
    for _ in range(20):  # quadratic convergence from 0: offsets are small angles
        res = _residuals(params, kinematics, rows)
        jac = _jacobian(params, kinematics, rows, free)
        combo = _unobservable(jac, free)
        if combo is not None:
            raise CalibrationError(f"zero calibration: the peaks cannot determine {combo}")
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        params[free] += step
        if np.max(np.abs(step)) < STEP_TOLERANCE_RAD:
            break
    res = _residuals(params, kinematics, rows)
    jac = _jacobian(params, kinematics, rows, free)
    dof = len(res) - len(free)
    var = float(res @ res) / dof if dof > 0 else float("nan")
    std = np.full(5, np.nan)
    std[free] = np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)) * var)
    deg = np.degrees
    offsets = {FIXED_BY_CONVENTION[kinematics]: 0.0, **{j: float(deg(params[i])) for i, j in enumerate(FITTED_JOINTS)}}
    stds = {FIXED_BY_CONVENTION[kinematics]: 0.0, **{j: float(deg(std[i])) for i, j in enumerate(FITTED_JOINTS)}}
    fit = ZeroFit(kinematics, offsets, stds, (float(deg(params[3])), float(deg(params[4]))),
                  (float(deg(std[3])), float(deg(std[4]))), deg(res), fit_tilt)
    log.info("zero fit: offsets %s deg, mirror tilt %s deg, residual rms %.4f deg",
             {k: round(v, 4) for k, v in offsets.items()}, np.round(fit.mirror_tilt_deg, 4).tolist(),
             fit.residual_rms_deg)
    if fit.residual_rms_deg > MAX_RESIDUAL_DEG:
        log.warning("zero fit: residual rms %.3f deg > %.3f deg: the rig does not follow the model "
                    "(arms not pointing at the centre, axes not coincident, or a bad scan)",
                    fit.residual_rms_deg, MAX_RESIDUAL_DEG)
    return fit


def corrected_rig(rig: RigConfig, fit: ZeroFit) -> RigConfig:
    """The rig with zero_offset_deg += Δ on every fitted joint (limits stay joint angles)."""
    axes = dict(rig.axes)
    for joint, delta in fit.offsets_deg.items():
        axes[joint] = replace(axes[joint], zero_offset_deg=axes[joint].zero_offset_deg + delta)
    return replace(rig, axes=axes)


# -- the stations ---------------------------------------------------------------------------------
#: Pairs of light azimuths (two-arm) or sample rotations (rotating-sample) 180° apart, tried in
#: this order; the pair whose scans best fit the limits is used (a detector azimuth scan
#: around ±180° does not fit limits of ±180°).
OUTER_PAIRS_DEG = ((0.0, 180.0), (90.0, -90.0), (45.0, -135.0), (-45.0, 135.0))


def _in_limits(rig: RigConfig, joint: str, value: float, margin: float = 0.0) -> float | None:
    lo, hi = rig.axes[joint].min_deg + margin, rig.axes[joint].max_deg - margin
    for v in (value, value - 360.0, value + 360.0):
        if lo <= v <= hi:
            return float(v)
    return None


def _candidates(rig: RigConfig, outer_pair, settings: ZeroSettings, signs: tuple[float, ...]) -> list[Station]:
    kin = rig.kinematics
    outer = FIXED_BY_CONVENTION[kin]
    out = []
    for outer_deg in outer_pair:
        o = _in_limits(rig, outer, outer_deg)
        if o is None:
            continue
        for theta in settings.zeniths_deg:
            for sign in signs:
                light_az = o if kin == "two-arm" else 0.0
                spec_az = light_az + (180.0 if sign > 0 else 0.0)  # the reflection's (lab) azimuth
                for branch, az, zen in (("+", spec_az, theta), ("-", spec_az + 180.0, -theta)):
                    held = {outer: o, "light_zenith": sign * theta}
                    label = f"{outer}={o:g} light_zenith={sign * theta:g} detector{branch}"
                    scans = []
                    a = _in_limits(rig, "detector_azimuth", float(wrap_deg(az)))
                    if a is not None and _scan_fits(rig, held, "detector_zenith", zen, a, settings):
                        scans.append("detector_zenith")
                        a_wide = _in_limits(rig, "detector_azimuth", float(wrap_deg(az)),
                                            (settings.window_deg + settings.approach_deg) * azimuth_scale(zen))
                        if a_wide is not None and _scan_fits(rig, held, "detector_azimuth", a_wide, zen, settings):
                            a = a_wide
                            scans.append("detector_azimuth")
                    if scans:
                        assert a is not None  # a scan is added only with the azimuth within the limits
                        out.append(Station(label, held, a, zen, tuple(scans)))
                    else:
                        log.info("zero calibration: station %s does not fit the rig's limits or collision rules", label)
    return out


def plan_stations(rig: RigConfig, settings: ZeroSettings = ZeroSettings()) -> list[Station]:
    """Stations within the rig's limits and clear of its collision rules, checked to
    determine every parameter before anything moves."""
    if rig.kinematics not in FIXED_BY_CONVENTION:
        raise CalibrationError(f"zero calibration: kinematics {rig.kinematics!r} is not supported "
                               f"(expected {', '.join(FIXED_BY_CONVENTION)})")
    # What separates the zenith offsets is arms whose zenith joints have equal and opposite
    # signs at a peak; either arm may go negative. A rotating sample's light is fixed in
    # azimuth, so its negative zenith is its only way to the other side: always both signs.
    # A two-arm rig tries the light at positive zeniths first (its detector may flip alone).
    options = ((1.0,), (1.0, -1.0)) if rig.kinematics == "two-arm" else ((1.0, -1.0),)
    for k, signs in enumerate(options):
        best: list[Station] = []
        for pair in OUTER_PAIRS_DEG:
            stations = _candidates(rig, pair, settings, signs)
            if sum(len(s.scans) for s in stations) > sum(len(s.scans) for s in best):
                best = stations
        try:
            check_observable(rig.kinematics, best, settings.fit_tilt)
        except CalibrationError:
            if k + 1 == len(options):
                raise
            continue
        return best
    raise AssertionError("unreachable")


def scan_points(centre_deg: float, half_width_deg: float, step_deg: float) -> np.ndarray:
    n = int(np.ceil(half_width_deg / step_deg))
    return centre_deg + step_deg * np.arange(-n, n + 1)


def azimuth_scale(zenith_deg: float) -> float:
    """Joint degrees of azimuth per degree of arc at this zenith (1/sin θ, capped near the pole)."""
    return 1.0 / max(abs(np.sin(np.radians(zenith_deg))), 0.05)


def _scan_fits(rig: RigConfig, held: Mapping[str, float], scanned: str, centre: float, other: float,
               settings: ZeroSettings) -> bool:
    """Every point of the nominal scan (with its approach, and room to re-centre by half a
    window) inside the limits, and no collision rule hit."""
    scale = 1.0 if scanned == "detector_zenith" else azimuth_scale(other)
    w = (settings.window_deg + settings.approach_deg) * scale
    points = scan_points(centre, w, settings.step_deg * scale)
    other_name = "detector_azimuth" if scanned == "detector_zenith" else "detector_zenith"
    joints = {n: np.full(points.size, v) for n, v in held.items()}
    joints[scanned] = points
    joints[other_name] = np.full(points.size, other)
    for name, values in joints.items():
        cfg = rig.axes[name]
        if values.min() < cfg.min_deg or values.max() > cfg.max_deg:
            return False
    # rotating-sample: the light's lab azimuth is 0 (for rules on delta_azimuth)
    joints.setdefault("light_azimuth", np.zeros(points.size))
    return not any(np.any(rule.hits(joints)) for rule in rig.geometry.collisions)
