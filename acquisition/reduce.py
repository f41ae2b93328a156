"""A campaign folder's journal -> BRDF samples (the first stage of ``gonio process``).

Reads the samples, darks and whites of the journal — photocell readings, or camera captures
reduced to ROI signal rates by :mod:`processing.captures` — and hands them to
:func:`processing.photocell.photocell_brdf`. Lives in acquisition because it knows the
journal; the arithmetic is processing's.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from processing.captures import CaptureSettings, capture_rate
from processing.photocell import NO_DARK, DriftFollowedWhite, PhotocellBRDF, ReferenceSeries, photocell_brdf

from .campaign import parse_campaign
from .executors import executor_for
from .journal import Journal

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CampaignSamples:
    """Measured BRDF samples of a campaign folder, angles in degrees."""

    phi_i: np.ndarray
    theta_i: np.ndarray
    phi_o: np.ndarray
    theta_o: np.ndarray
    t_s: np.ndarray
    brdf: PhotocellBRDF
    isotropic: bool
    reciprocal: bool
    campaign_name: str


def _series(rows, readings) -> ReferenceSeries:
    if not rows:
        return ReferenceSeries(np.zeros(0), np.zeros(0), np.zeros(0))
    ok = np.all(np.isfinite(readings), axis=1)
    for r in np.asarray(rows, dtype=object)[~ok]:
        log.warning("%s reference #%d is unusable and left out", r.kind, r.seq)
    return ReferenceSeries.from_repeats([r.t_start_s for r, good in zip(rows, ok) if good], readings[ok])


def _darks_to_subtract(folder: Path, meta: dict, darks: list) -> list:
    """The dark references to subtract: none when the journal has none (a light that cannot
    be switched, ``dark_every = 0``) or when the rig's detector subtracts its own dark
    (``dark_corrected = true``); either way it is said in the log."""
    rig_text = meta.get("rig_text", "")
    if rig_text:
        if tomllib.loads(rig_text).get("detector", {}).get("dark_corrected", False):
            log.info("%s: the detector subtracts its own dark (dark_corrected = true): no dark subtraction%s", folder,
                     f"; {len(darks)} dark reference(s) in the journal left unused" if darks else "")
            return []
    if not darks:
        log.info("%s: no dark references in the journal: no dark subtraction (readings taken as dark-corrected)",
                 folder)
    return darks


def _calibrated_white(folder: Path, meta: dict, white, drift_series, dark_series, t0_s: float) -> dict:
    """photocell_brdf's white arguments for a journal whose whites are drift readings on the
    sample: the level of the white calibration measured before the run, carried along them."""
    from drivers.rig import parse_rig

    from calibration.white_level import detector_identity

    if white is None or white.level is None:
        raise ValueError(f"{folder}: the journal follows the lamp on the sample (white_mode = \"calibration\"), so the "
                         "absolute scale is the white calibration measured before the run; give --white WHITE.toml"
                         + ("" if white is None else f" (white calibration {white.id} holds no measurement)"))
    rig = parse_rig(tomllib.loads(meta["rig_text"]), folder / "rig.toml") if meta.get("rig_text") else None
    if rig is not None and rig.detector is not None:
        here = detector_identity(rig.detector, meta.get("simulated") == "True")
        if here != white.level.detector:
            raise ValueError(f"{folder}: white calibration {white.id} was measured with {white.level.detector}; the "
                             f"campaign's detector is {here}")
    level = white.level
    log.info("%s: absolute scale from white calibration %s (measured %s), the lamp followed on the sample", folder,
             white.id, level.measured_utc)
    return {"whites": DriftFollowedWhite(level.net, level.net_sem, drift_series, dark_series, t0_s),
            "white_darks": NO_DARK, "white_brf": white, "white_theta_i_deg": level.theta_i_deg,
            "white_theta_o_deg": level.theta_o_deg}


def _rate_job(args):
    files, exposures, repeats, settings = args
    return capture_rate(files, exposures, repeats, settings)


def _camera_readings(folder: Path, rows, repeats: int, settings: CaptureSettings, scheduler) -> np.ndarray:
    """ROI signal rates (rows, repeats) of camera captures, computed in parallel."""
    jobs = [([str(folder / f) for f in r.files], r.exposures_s, repeats, settings) for r in rows]
    with executor_for(len(jobs), scheduler) as pool:
        results = list(pool.map(_rate_job, jobs))
    merged = any(res.merged for res in results)
    log.info("camera captures: %d capture sets decoded%s", len(results),
             ", HDR-merged" if merged else "; single exposure: HDR merge skipped")
    for row, res in zip(rows, results):
        for problem in res.problems:
            log.warning("%s #%d: %s (left out)", row.kind, row.seq, problem)
    return np.array([res.rates for res in results], dtype=float).reshape(len(rows), repeats)


def load_samples(folder: str | Path, *, scheduler=None, capture_settings: CaptureSettings = CaptureSettings(),
                 white=None, drift=None) -> CampaignSamples:
    """The folder's samples as BRDF values (dark-corrected, white-normalized).

    Photocell readings are used as they are; camera captures are decoded, HDR-merged and
    ROI-averaged first (:mod:`processing.captures`), on the local cores or a Dask cluster
    (``scheduler``). A capture that cannot be decoded is reported and left out.

    ``white``: a white-reference calibration (its reflectance factor, constant or a BRF
    table, replaces the campaign's ``white_reflectance``); a journal of ``white_mode =
    "calibration"`` (drift rows, no whites) needs one with its measured level. ``drift``: a
    lamp-drift model to use in place of interpolating the white references (or the drift
    readings).
    """
    folder = Path(folder)
    with Journal.open(folder) as j:
        meta = j.meta()
        rows = list(j.rows())
    campaign = parse_campaign(tomllib.loads(meta["campaign_text"]), folder / "campaign.toml", meta["campaign_text"]) \
        if meta.get("campaign_text") else None
    samples = [r for r in rows if r.kind == "sample"]
    if not samples:
        raise ValueError(f"{folder}: the journal holds no samples yet")
    camera = any(isinstance(v, str) for r in samples[:1] for vals in r.readings for v in vals)
    whites = [r for r in rows if r.kind == "white"]
    drifts = [r for r in rows if r.kind == "drift"]  # white_mode = "calibration": the lamp followed on the sample
    if not whites and not drifts:
        raise ValueError(f"{folder}: no white reference in the journal; absolute BRDF values need one "
                         "(set reference.white_every_s in the campaign)")
    references = whites or drifts
    darks = _darks_to_subtract(folder, meta, [r for r in rows if r.kind == "dark"])
    repeats = campaign.repeats if campaign else len(np.ravel(samples[0].readings))
    if camera:
        all_readings = _camera_readings(folder, samples + references + darks, repeats, capture_settings, scheduler)
    else:
        all_readings = np.array([np.ravel(r.readings) for r in samples + references + darks], dtype=float)
    readings = all_readings[:len(samples)]
    reference_readings = all_readings[len(samples):len(samples) + len(references)]
    dark_series = _series(darks, all_readings[len(samples) + len(references):]) if darks else None  # none: nothing subtracted
    reference_series = _series(references, reference_readings)
    if len(reference_series.t_s) == 0:
        raise ValueError(f"{folder}: no usable {references[0].kind} reference (every one failed to decode or saturated)")
    if drift is not None:
        reference_series = drift
    if whites:
        white_terms = {"whites": reference_series, "white_reflectance": None if white is not None else
                       (campaign.white_reflectance if campaign else 0.99), "white_brf": white,
                       "white_theta_i_deg": whites[0].theta_i, "white_theta_o_deg": whites[0].theta_o}
    else:
        white_terms = _calibrated_white(folder, meta, white, reference_series, dark_series, drifts[0].t_start_s)
    t = np.array([r.t_start_s for r in samples])
    theta_i = np.array([r.theta_i for r in samples])
    brdf = photocell_brdf(readings, t, theta_i, darks=dark_series, **white_terms)
    return CampaignSamples(np.array([r.phi_i for r in samples]), theta_i, np.array([r.phi_o for r in samples]),
                           np.array([r.theta_o for r in samples]), t, brdf,
                           bool(campaign and campaign.isotropic), bool(campaign and campaign.reciprocal),
                           meta.get("campaign_name", ""))
