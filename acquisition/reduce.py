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
from processing.photocell import PhotocellBRDF, ReferenceSeries, photocell_brdf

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
    table, replaces the campaign's ``white_reflectance``); ``drift``: a lamp-drift model to
    use in place of interpolating the white references.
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
    if not whites:
        raise ValueError(f"{folder}: no white reference in the journal; absolute BRDF values need one "
                         "(set reference.white_every_s in the campaign)")
    darks = _darks_to_subtract(folder, meta, [r for r in rows if r.kind == "dark"])
    rho = campaign.white_reflectance if campaign else 0.99
    white_theta = whites[0].theta_i
    repeats = campaign.repeats if campaign else len(np.ravel(samples[0].readings))
    if camera:
        rows = samples + whites + darks
        all_readings = _camera_readings(folder, rows, repeats, capture_settings, scheduler)
        readings = all_readings[:len(samples)]
        white_readings = all_readings[len(samples):len(samples) + len(whites)]
        dark_readings = all_readings[len(samples) + len(whites):]
    else:
        readings = np.array([np.ravel(r.readings) for r in samples], dtype=float)
        white_readings = np.array([np.ravel(r.readings) for r in whites], dtype=float)
        dark_readings = np.array([np.ravel(r.readings) for r in darks], dtype=float)
    t = np.array([r.t_start_s for r in samples])
    theta_i = np.array([r.theta_i for r in samples])
    white_series = _series(whites, white_readings)
    if len(white_series.t_s) == 0:
        raise ValueError(f"{folder}: no usable white reference (every one failed to decode or saturated)")
    brdf = photocell_brdf(readings, t, theta_i, whites=drift if drift is not None else white_series,
                          darks=_series(darks, dark_readings) if darks else None,  # none: nothing subtracted
                          white_reflectance=None if white is not None else rho, white_brf=white,
                          white_theta_i_deg=white_theta, white_theta_o_deg=whites[0].theta_o)
    return CampaignSamples(np.array([r.phi_i for r in samples]), theta_i, np.array([r.phi_o for r in samples]),
                           np.array([r.theta_o for r in samples]), t, brdf,
                           bool(campaign and campaign.isotropic), bool(campaign and campaign.reciprocal),
                           meta.get("campaign_name", ""))
