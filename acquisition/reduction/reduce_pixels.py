"""Camera campaigns, per pixel: every super-pixel of every capture is a BRDF sample.

For a capture at configuration (ωi, ωo) the camera sits on the detector arm at
ωo·detector_distance, aimed at the sample centre, turned about its axis as the arm carries it
(the row's detector joints: on the normal, through the pole, on a turntable;
:func:`drivers.kinematics.detector_camera`), and the light at ωi·light_distance (the rig's
geometry; ``camera`` calibration gives the intrinsics, else the rig's simulated-camera
options). Each super-pixel p sees its own point P of the sample, hence its own ωi(p), ωo(p)
and irradiance E(p) = I cos θi(p)/|L − P|². With the white reference imaged the same way,

    f_r(p) = (S(p) − D(p)) / (W(p) − D(p)) · ρ_w/π · E_w(p) / E_s(p)

— the pixel's own sensitivity (vignetting, flat field) cancels, and so does the lamp's
power, interpolated in time between white references.

With a ``pose`` calibration (:mod:`calibration.pose`) the directions are the sample's own:
the pose, found with the detector arm at its ``detector_deg``, says where the sample frame
sits relative to the nominal one (a tilt, a rotation about the normal, an offset —
:meth:`calibration.pose.SamplePose.mount`), and every capture's camera and light are moved
into that frame before :func:`calibration.pose.pixel_geometry` traces the pixels. Without
it the sample is taken to be exactly where the rig's geometry puts it.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acquisition.campaign import journal_campaign
from acquisition.reduction.executors import executor_for
from acquisition.run.journal import Journal
from drivers.kinematics import detector_arm_azimuth_deg, detector_camera, directions
from drivers.rig import parse_rig
from processing.captures import CaptureSettings, RateMap, capture_rate_map

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PixelSamples:
    """Per-pixel BRDF samples: angles [deg], f_r [1/sr], its standard uncertainty."""

    phi_i: np.ndarray
    theta_i: np.ndarray
    phi_o: np.ndarray
    theta_o: np.ndarray
    f_r: np.ndarray
    sigma: np.ndarray


def _map_job(args):
    files, exposures, repeats, settings = args
    return capture_rate_map(files, exposures, repeats, settings)


def _angles(v):
    return (np.degrees(np.arctan2(v[..., 1], v[..., 0])),
            np.degrees(np.arctan2(np.hypot(v[..., 0], v[..., 1]), v[..., 2])))


def pose_mount(pose, geometry):
    """Where ``pose`` (a :class:`calibration.pose.SamplePose`) says the sample sits in the
    nominal frame: the pose compared with the nominal camera at its ``detector_deg`` — a
    configuration (φo, θo) in the sample's frame, reached with a positive zenith joint, so on
    the normal the arm's azimuth is φo (:func:`drivers.kinematics.detector_camera`)."""
    rotation, position = detector_camera(*pose.detector_deg, geometry.detector_distance_m)
    return pose.mount(rotation, position)


def capture_geometry(camera_matrix, dist_coeffs, geometry, config_deg, u_px, v_px, *, mount=None,
                     arm_azimuth_deg=None):
    """Per-pixel geometry of one capture at ``config_deg`` (φi, θi, φo, θo), and each pixel's
    irradiance per unit lamp intensity, cos θi(p) / |L − P|².

    The camera rides the detector arm (``arm_azimuth_deg``, the arm's azimuth joint in the
    sample's frame, sets its roll: :func:`drivers.kinematics.detector_camera`), the light is
    a point at the light distance; with a ``mount`` (:func:`pose_mount`) both move into the
    sample's own frame before :func:`calibration.pose.pixel_geometry` traces the pixels.
    """
    from calibration.pose import pixel_geometry

    phi_i, theta_i, phi_o, theta_o = config_deg
    rot, cam = detector_camera(phi_o, theta_o, geometry.detector_distance_m, arm_azimuth_deg)
    light = directions(phi_i, theta_i) * geometry.light_distance_m
    if mount is not None:  # into the sample's own frame
        (rot, cam), light = mount.camera(rot, cam), mount.point(light)
    geo = pixel_geometry(camera_matrix, dist_coeffs, rot, cam, light, u_px=u_px, v_px=v_px)
    d2 = np.sum((light - geo.point_m) ** 2, axis=-1)
    return geo, np.clip(geo.wi[..., 2], 0.0, None) / d2


def load_pixel_samples(folder: str | Path, *, stride: int = 2, camera=None, pose=None, scheduler=None,
                       capture_settings: CaptureSettings = CaptureSettings()) -> PixelSamples:
    """Per-pixel samples of a camera campaign folder (see the module notes).

    Parameters
    ----------
    stride : int
        Use every ``stride``-th super-pixel in each direction (bounds the sample count).
    camera : calibration.camera.CameraCalibration, optional
        Intrinsics and distortion; default: the rig's ``simulated-camera`` options.
    pose : calibration.pose.SamplePose, optional
        The sample's calibrated pose; default: the nominal one (see the module notes).
    """
    folder = Path(folder)
    with Journal.open(folder, read_only=True) as j:
        meta = j.meta()
        rows = list(j.rows())
    rig = parse_rig(tomllib.loads(meta["rig_text"]), folder / "rig.toml")
    campaign = journal_campaign(meta, folder)
    rho = campaign.white_reflectance if campaign is not None else 0.99
    repeats = campaign.repeats if campaign is not None else 1
    samples = [r for r in rows if r.kind == "sample"]
    whites = [r for r in rows if r.kind == "white"]
    darks = [r for r in rows if r.kind == "dark"]
    if not samples or not isinstance(np.ravel(samples[0].readings)[0], str):
        raise ValueError(f"{folder}: not a camera campaign (no image files in the journal)")
    if not whites and any(r.kind == "drift" for r in rows):
        raise ValueError(f"{folder}: per-pixel processing divides by captures of the white standard, and this campaign "
                         "followed the lamp on the sample instead (white_mode = \"calibration\"): process it without "
                         "--pixels, or measure with white_mode = \"changer\" or \"operator\"")
    if not whites:
        raise ValueError(f"{folder}: no white reference in the journal; absolute BRDF values need one")
    if camera is not None:
        k, dist, width, height = camera.matrix, camera.dist, camera.width, camera.height
    else:
        o = rig.detector.options if rig.detector else {}
        if rig.detector is None or rig.detector.driver != "simulated-camera":
            raise ValueError(f"{folder}: give the camera calibration (intrinsics) for per-pixel processing")
        width, height, f = o.get("width", 320), o.get("height", 240), o.get("focal_px", 1200.0)
        k = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
        dist = np.zeros(5)
    g = rig.geometry
    mount = None
    if pose is not None:
        if tuple(pose.image_size) != (width, height):
            raise ValueError(f"pose {pose.id}: found on {pose.image_size[0]}x{pose.image_size[1]} images, the camera "
                             f"of {folder} is {width}x{height}")
        mount = pose_mount(pose, g)
        log.info("pose %s: sample tilted %.3f deg from the nominal normal, offset %s mm", pose.id, mount.tilt_deg(),
                 np.round(mount.translation_m * 1e3, 2).tolist())
    everything = samples + whites + darks
    jobs = [([str(folder / f) for f in r.files], r.exposures_s, repeats, capture_settings) for r in everything]
    with executor_for(len(jobs), scheduler) as pool:
        maps: list[RateMap] = list(pool.map(_map_job, jobs))
    for r, m in zip(everything, maps):
        for p in m.problems:
            log.warning("%s #%d: %s (left out)", r.kind, r.seq, p)
    h2, w2 = next(m.rate.shape for m in maps if m.rate.size)
    vv, uu = np.mgrid[0:h2:stride, 0:w2:stride]
    u_px, v_px = 2.0 * uu + 0.5, 2.0 * vv + 0.5  # super-pixel centres in pixel coordinates

    def geometry(row):
        return capture_geometry(k, dist, g, (row.phi_i, row.theta_i, row.phi_o, row.theta_o), u_px, v_px, mount=mount,
                                arm_azimuth_deg=detector_arm_azimuth_deg(rig.kinematics, row.joints))

    def at(series_rows, series_maps, t):
        """Time-interpolated map of a reference series (nearest outside it); captures that
        failed to decode are left out."""
        usable = [(r, m) for r, m in zip(series_rows, series_maps) if m.rate.size]
        if not usable:
            raise ValueError(f"{folder}: no usable {series_rows[0].kind} reference capture "
                             "(every one failed to decode)")
        times = np.array([r.t_start_s for r, _ in usable])
        stack = np.stack([m.rate[vv, uu] for _, m in usable])
        if len(times) == 1:
            return stack[0]
        idx = np.clip(np.searchsorted(times, t), 1, len(times) - 1)
        w = np.clip((t - times[idx - 1]) / (times[idx] - times[idx - 1]), 0.0, 1.0)
        return (1 - w) * stack[idx - 1] + w * stack[idx]

    white_maps = maps[len(samples):len(samples) + len(whites)]
    dark_maps = maps[len(samples) + len(whites):]
    w_geo, w_irr = geometry(next(r for r, m in zip(whites, white_maps) if m.rate.size)
                            if any(m.rate.size for m in white_maps) else whites[0])
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("phi_i", "theta_i", "phi_o", "theta_o", "f_r", "sigma")}
    for row, m in zip(samples, maps[:len(samples)]):
        if not m.rate.size:
            continue
        geo, irr = geometry(row)
        dark = at(darks, dark_maps, row.t_start_s) if darks else 0.0
        white = at(whites, white_maps, row.t_start_s) - dark
        signal = m.rate[vv, uu] - dark
        ok = geo.mask & w_geo.mask & m.valid[vv, uu] & np.isfinite(white) & (white > 0) & (irr > 0)
        f = signal[ok] / white[ok] * rho / np.pi * w_irr[ok] / irr[ok]
        sig = np.sqrt(np.nan_to_num(m.variance[vv, uu][ok])) / white[ok] * rho / np.pi * w_irr[ok] / irr[ok]
        p_i, t_i = _angles(geo.wi[ok])
        p_o, t_o = _angles(geo.wo[ok])
        for key, val in zip(out, (p_i, t_i, p_o, t_o, f, sig)):
            out[key].append(val)
    arrays = {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}
    log.info("per-pixel samples: %d from %d captures", len(arrays["f_r"]), len(samples))
    return PixelSamples(**arrays)
