"""A campaign folder's journal -> BRDF samples (the first stage of ``gonio process``).

Reads the samples, darks and whites of the journal — photocell readings, or camera captures
reduced to ROI signal rates by :mod:`processing.captures` — and hands them to
:func:`processing.photocell.photocell_brdf`. Lives in acquisition because it knows the
journal; the arithmetic is processing's.

A fly scan's ``segment`` rows (:mod:`acquisition.run.journal`) become samples too, one per
reading: its window's start and end on the position stream (the joints interpolated in time,
the StartedMove's start prepended) give the path fractions s₀, s₁ of the window on the
segment, and the fraction at the window's centre in time its speed within the window;
:func:`processing.smear.desmear` assigns the reading to the window's time-weighted centroid
and corrects the box average to second order (½ V f'' from its neighbours on the same
segment), propagating the variance; the configuration at that centroid is the sample's.
Readings whose centre the rig cannot measure there (the detector shadowing the light, a
zenith limit: :func:`acquisition.scans.fly.path_reasons`) are dropped, counted and logged. f_r then
comes from the same :func:`~processing.photocell.photocell_brdf` with the run's darks and
whites as the stop-and-go samples'. One reading has no repeats to give its noise, so its
standard deviation is estimated from the scatter of the segment's readings about their
neighbours (:func:`reading_sigma`), which a smooth lobe leaves to the noise.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acquisition.campaign import Campaign, journal_campaign
from acquisition.reduction.executors import executor_for
from acquisition.run.journal import Journal
from processing.captures import CaptureSettings, capture_rate
from processing.photocell import NO_DARK, DriftFollowedWhite, PhotocellBRDF, ReferenceSeries, photocell_brdf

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
    #: The journal row of each sample (its ``seq``; a fly reading: its segment's), and the
    #: reading's index among that row's readings (a fly reading: in its segment's buffer;
    #: -1 for a stop-and-go sample, whose readings are its repeats). None: not from a journal.
    seq: np.ndarray | None = None
    reading: np.ndarray | None = None
    #: The campaign as run (None: built in Python, no text in the journal) and the journal's
    #: meta, as :func:`load_samples` read them: what processing needs of the journal, read once.
    campaign: Campaign | None = None
    meta: dict | None = None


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
    from calibration.white_level import detector_identity
    from drivers.rig import parse_rig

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
    with Journal.open(folder, read_only=True) as j:
        meta = j.meta()
        rows = list(j.rows())
    campaign = journal_campaign(meta, folder)
    samples = [r for r in rows if r.kind == "sample"]
    segments = [r for r in rows if r.kind == "segment"]
    if not samples and not segments:
        raise ValueError(f"{folder}: the journal holds no samples yet")
    camera = any(isinstance(v, str) for r in samples[:1] for vals in r.readings for v in vals)
    whites = [r for r in rows if r.kind == "white"]
    drifts = [r for r in rows if r.kind == "drift"]  # white_mode = "calibration": the lamp followed on the sample
    if not whites and not drifts:
        raise ValueError(f"{folder}: no white reference in the journal; absolute BRDF values need one "
                         "(set reference.white_every_s in the campaign)")
    references = whites or drifts
    darks = _darks_to_subtract(folder, meta, [r for r in rows if r.kind == "dark"])
    repeats = campaign.repeats if campaign else len(np.ravel((samples or references)[0].readings))
    if camera:
        all_readings = _camera_readings(folder, samples + references + darks, repeats, capture_settings, scheduler)
    else:
        all_readings = np.array([np.ravel(r.readings) for r in samples + references + darks], dtype=float)
    readings = all_readings[:len(samples)]
    reference_readings = all_readings[len(samples):len(samples) + len(references)]
    # none: nothing subtracted
    dark_series = _series(darks, all_readings[len(samples) + len(references):]) if darks else None
    reference_series = _series(references, reference_readings)
    if len(reference_series.t_s) == 0:
        raise ValueError(f"{folder}: no usable {references[0].kind} reference "
                         "(every one failed to decode or saturated)")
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
    angles = [np.array([getattr(r, k) for r in samples], dtype=float) for k in ("phi_i", "theta_i", "phi_o", "theta_o")]
    brdf = photocell_brdf(readings, t, theta_i, darks=dark_series, **white_terms) if samples else \
        PhotocellBRDF(np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool))
    seq = np.array([r.seq for r in samples], dtype=np.int64)
    index = np.full(len(samples), -1, dtype=np.int64)
    if segments:
        fly_angles, fly_t, fly_brdf, fly_seq, fly_index = _fly_samples(folder, meta, segments, dark_series, white_terms)
        angles = [np.concatenate([a, b]) for a, b in zip(angles, fly_angles)]
        t = np.concatenate([t, fly_t])
        brdf = PhotocellBRDF(*(np.concatenate([getattr(brdf, k), getattr(fly_brdf, k)])
                               for k in ("f_r", "sigma", "valid")))
        seq, index = np.concatenate([seq, fly_seq]), np.concatenate([index, fly_index])
    return CampaignSamples(angles[0], angles[1], angles[2], angles[3], t, brdf,
                           bool(campaign and campaign.isotropic), bool(campaign and campaign.reciprocal),
                           meta.get("campaign_name", ""), seq, index, campaign, meta)


#: Readings on either side whose scatter estimates a fly reading's noise (:func:`reading_sigma`).
SIGMA_HALF_WINDOW = 10


def reading_sigma(values) -> np.ndarray:
    """Each reading's standard deviation from the scatter of a segment's readings.

    r_k = y_k − (y_{k−1} + y_{k+1})/2 is the noise of three readings (variance 1.5 σ²) plus the
    lobe's curvature over two intervals, which is small on a segment sampled finely; σ_k² is
    the median of r² over the :data:`SIGMA_HALF_WINDOW` readings on either side (near an end,
    the same number of the nearest ones), divided by
    1.5 × 0.4549 (the median of a χ²₁), robust to a reading that jumps. Shot noise varies along
    the lobe, hence the window. At least the readings' resolution (their smallest step, /√12);
    fewer than 3 readings, or readings all equal: NaN.
    """
    y = np.asarray(values, dtype=float)
    n = len(y)
    if n < 3:
        return np.full(n, np.nan)
    r2 = (y[1:-1] - 0.5 * (y[:-2] + y[2:])) ** 2  # r2[j] belongs to reading j + 1
    width = min(2 * SIGMA_HALF_WINDOW + 1, len(r2))
    medians = np.median(np.lib.stride_tricks.sliding_window_view(r2, width), axis=1)
    # near a segment's ends the window slides inward: always `width` residuals, none repeated
    first = np.clip(np.arange(n) - 1 - SIGMA_HALF_WINDOW, 0, len(r2) - width)
    sigma = np.sqrt(medians[first] / (1.5 * 0.4549364))
    # never below the readings' own resolution (the smallest step between two of them, /√12):
    # a still arm on a coarse range reads the same digits again, which is not zero noise
    steps = np.abs(np.diff(y))
    steps = steps[steps > 0]
    return np.maximum(sigma, steps.min() / np.sqrt(12.0)) if len(steps) else np.where(sigma > 0, sigma, np.nan)


def _interp_joints(record: dict, segment, t) -> dict[str, np.ndarray]:
    """Every joint of the segment at the times ``t``: the moving ones from the position
    stream (with the StartedMove's start position at its start time), the held ones still."""
    out = {k: np.full(np.shape(t), float(v)) for k, v in segment.start_deg.items()}
    started = record["started"]
    for k, st in record["stream"].items():
        ts = np.concatenate([[started["t_start_s"]], st["t_s"]])
        deg = np.concatenate([[started["start_deg"].get(k, segment.start_deg[k])], st["deg"]])
        order = np.argsort(ts, kind="stable")
        out[k] = np.interp(t, ts[order], deg[order])
    return out


def _joints_at_fraction(record: dict, segment, s, fraction) -> dict[str, np.ndarray]:
    """Every joint where the stream shows the lead joint at path fraction ``s``: the instant
    found on the stream's (monotone) fraction, the joints interpolated there — so a joint
    whose profile the servos rounded is where it really was, not where the straight line
    would put it."""
    started = record["started"]
    lead_t = np.concatenate([[started["t_start_s"]], record["stream"][segment.lead]["t_s"]])
    lead_t = np.sort(lead_t)
    along = np.maximum.accumulate(np.asarray(fraction(lead_t), dtype=float))  # encoder jitter at rest
    t = np.interp(np.clip(s, along[0], along[-1]), along, lead_t)
    return _interp_joints(record, segment, t)


def _fly_samples(folder: Path, meta: dict, segments, dark_series, white_terms):
    """A fly folder's segment rows -> (angles (4 arrays), window-centre times, PhotocellBRDF,
    each reading's segment seq and index in its buffer) (module notes)."""
    from acquisition.scans.fly import path_reasons
    from drivers.fly import FlySegment
    from drivers.kinematics import REASONS, joints_to_angles
    from drivers.rig import parse_rig
    from processing.smear import desmear

    rig = parse_rig(tomllib.loads(meta["rig_text"]), folder / "rig.toml")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("phi_i", "theta_i", "phi_o", "theta_o", "t", "y", "sigma",
                                                          "seq", "index")}
    dropped: dict[str, int] = {}
    for row in segments:
        record = row.device_state["fly"]
        seg = FlySegment.from_json(record["segment"])
        y = np.asarray(row.readings[0], dtype=float)
        t0 = np.asarray(record["window_start_s"], dtype=float)
        trusted = np.ones(len(y), dtype=bool)
        trusted[[i for i in record.get("suspect", []) if 0 <= i < len(y)]] = False
        index = np.flatnonzero(trusted)  # each reading's place in the segment's buffer
        if not trusted.all():  # flagged by the meter (auto-ranging): neither a sample nor a neighbour
            dropped["flagged by the meter"] = dropped.get("flagged by the meter", 0) + int((~trusted).sum())
            y, t0 = y[trusted], t0[trusted]
            if not len(y):
                continue
        t1 = t0 + float(record["integration_s"])
        lead = seg.lead
        span = float(seg.end_deg[lead]) - float(seg.start_deg[lead])

        def fraction(t):
            return (_interp_joints(record, seg, t)[lead] - float(seg.start_deg[lead])) / span

        got = desmear(y, fraction(t0), fraction(t1), np.full(len(y), int(record["item"])), reading_sigma(y) ** 2,
                      s_mid=fraction(0.5 * (t0 + t1)))
        y, s_c, sigma = got.values, got.s_centre, np.sqrt(got.variances)
        joints = _joints_at_fraction(record, seg, s_c, fraction)
        reason = path_reasons(rig, joints)
        for code in np.unique(reason[reason != 0]):
            dropped[REASONS[int(code)]] = dropped.get(REASONS[int(code)], 0) + int(np.sum(reason == code))
        keep = reason == 0
        angles = joints_to_angles(rig.kinematics, {k: v[keep] for k, v in joints.items()})
        for key, a in zip(("phi_i", "theta_i", "phi_o", "theta_o"), angles):
            parts[key].append(np.asarray(a, dtype=float))
        parts["t"].append(0.5 * (t0 + t1)[keep])
        parts["y"].append(y[keep])
        parts["sigma"].append(np.asarray(sigma, dtype=float)[keep])
        parts["seq"].append(np.full(int(keep.sum()), row.seq, dtype=np.int64))
        parts["index"].append(index[keep])
    if dropped:
        log.warning("%s: %d fly reading(s) dropped: their window centre not measurable there, or flagged (%s)", folder,
                    sum(dropped.values()), ", ".join(f"{k} {n}" for k, n in sorted(dropped.items())))
    cat = {k: np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k in ("seq", "index") else float)
           for k, v in parts.items()}
    brdf = photocell_brdf(cat["y"][:, None], cat["t"], cat["theta_i"], darks=dark_series, **white_terms)
    # one reading: sem is NaN; its σ carried through the same (linear) map from reading to f_r
    shifted = photocell_brdf((cat["y"] + cat["sigma"])[:, None], cat["t"], cat["theta_i"], darks=dark_series,
                             **white_terms)
    sigma_f = np.where(brdf.valid, np.abs(shifted.f_r - brdf.f_r), np.nan)
    log.info("%s: %d fly readings from %d segments", folder, len(cat["y"]), len(segments))
    return [cat[k] for k in ("phi_i", "theta_i", "phi_o", "theta_o")], cat["t"], \
        PhotocellBRDF(brdf.f_r, sigma_f, brdf.valid), cat["seq"], cat["index"]
