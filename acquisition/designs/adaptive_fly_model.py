"""The adaptive fly design's decisions: the grouped reconstruction, the candidate sweeps and
their greedy choice, the next stage, and the study (:mod:`acquisition.designs.adaptive_fly` module
notes are the reference)."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from acquisition.designs.adaptive import zenith_limit
from acquisition.designs.adaptive_fly import (
    CANDIDATE_PHI_STEP_DEG,
    CANDIDATE_POINT_DEG,
    CANDIDATE_PSI_DEG,
    CANDIDATE_THETA_STEP_DEG,
    ERROR_NEIGHBOURS,
    MAX_SWEEPS_PER_STAGE,
    FlyStage,
    Sweep,
    build_fly_plan,
    fly_stage,
    pilot_fly_stage,
    sweep_configurations,
)
from acquisition.designs.base import StagePolicy
from acquisition.scans.fly import path_ids

log = logging.getLogger("acquisition.designs.adaptive_fly")

#: Whether half planes are candidates too (each weighed by its cost against the whole plane).
#: Measured (validation error at 0.1 / 0.25 h): the demo sample 2.1 / 0.52 % whole planes only,
#: 1.07 / 0.23 % halves only, 2.0 / 0.25 % both; the two-lobe + retro MERL sample 5.5 / 1.4 %,
#: 12 / 4.9 %, 11 / 2.6 % — halves leave the retro-reflection region (5–20° from ωi) between
#: paths, and the path-out residuals do not see it in time. Off: whole planes.
CANDIDATE_HALVES = False
#: Neighbours searched for a sample's nearest sample of another path (its path-out reach δ).
PATH_OUT_NEIGHBOURS = 64
#: A candidate point's gain is ê² · min(cap, (d/δ̄)^p): the squared error grows with the
#: distance from the data as the path-out residuals measured it at their own reach δ̄ (p = 4:
#: the bias of a local linear fit, ∝ d², squared), capped where that extrapolation means nothing.
GAIN_POWER = 4.0
GAIN_CAP = 16.0
#: The error densities get this fraction of their mean added (a region whose residuals are
#: all noise is still worth covering, by distance).
DENSITY_FLOOR = 0.05
#: Below this θh [deg] the placement's embedding fades φd out (:func:`_embed`).
SPECULAR_BAND_DEG = 2.0
def reconstruct_grouped(campaign, samples, fit, warp):
    """:class:`processing.scattered.ScatteredBRDF` of the valid samples (the lobe's warp, the
    fit as the prior as :func:`acquisition.designs.adaptive_stages.reconstruct`), LOO leaving out whole paths."""
    from acquisition.designs.adaptive_model import valid_samples
    from processing.models import CookTorrance
    from processing.scattered import ScatteredBRDF

    ok, f = valid_samples(samples)
    prior = CookTorrance(fit["kd"], fit["ks"], fit["roughness"], fit["ior"]) \
        if (fit is not None and campaign.design.prior == "cook-torrance") else None
    return ScatteredBRDF.from_samples(samples.phi_i[ok], samples.theta_i[ok], samples.phi_o[ok], samples.theta_o[ok],
                                      f[ok], isotropic=campaign.isotropic, reciprocal=campaign.reciprocal, prior=prior,
                                      warp=warp, max_zenith_deg=campaign.grid.max_zenith_deg,
                                      groups=path_ids(samples)[ok])


def _embed(campaign, warp, phi_i, theta_i, phi_o, theta_o, copies: bool):
    """Points of the reconstruction's embedding (u(θh), s·ωd; anisotropic: the half vector's
    disk point), with the reciprocal copies (ωd → (−x, −y, z)) when ``copies``."""
    from acquisition.designs.adaptive_model import sample_directions
    from processing.geometry import half_diff_angles
    from processing.scattered import DIFF_SCALE

    wi, wo = sample_directions(phi_i, theta_i, phi_o, theta_o)
    th, ph, td, pd = (np.asarray(a, dtype=np.float64) for a in half_diff_angles(wi, wo))
    u = warp(th)
    # φd means nothing at θh = 0 (there ωo is ωi's mirror image): it fades out below
    # SPECULAR_BAND, or a point at the exact specular direction is "far" from its neighbours
    fade = np.minimum(1.0, th / np.radians(SPECULAR_BAND_DEG))
    d = DIFF_SCALE * np.stack([fade * np.sin(td) * np.cos(pd), fade * np.sin(td) * np.sin(pd), np.cos(td)], axis=1)
    head = u[:, None] if campaign.isotropic else np.stack([u * np.cos(ph), u * np.sin(ph)], axis=1)
    x = np.concatenate([head, d], axis=1)
    if copies and campaign.reciprocal:
        y = x.copy()
        y[:, -3:-1] *= -1.0
        x = np.concatenate([x, y])
    return x


def candidate_sweeps(campaign, rig) -> list[Sweep]:
    """The candidate sweeps (module notes, 4), in a fixed order."""
    zmax = zenith_limit(campaign, rig)
    thetas = np.arange(0.0, zmax + 1e-9, CANDIDATE_THETA_STEP_DEG)
    psis = sorted({p for a in CANDIDATE_PSI_DEG for p in (a, -a) if -90.0 < p <= 90.0})
    phis = [0.0] if campaign.isotropic else list(np.arange(0.0, 360.0 - 1e-9, CANDIDATE_PHI_STEP_DEG))
    halves = (0, 1, -1) if CANDIDATE_HALVES else (0,)
    return [Sweep(float(p), float(t), float(s), h) for p in phis for t in thetas for s in psis for h in halves]


def _choose(campaign, rig, samples, warp, recon, taken_sweeps, count_max: int, spread: bool = False,
            move_s: float = 1.0):
    """The greedy order of candidate sweeps (module notes, 4), up to ``count_max``; ``spread``:
    coverage alone (every point's gain its squared distance d² from the data). A candidate's
    gain is weighed against its cost in seconds: ``move_s`` (the stages' motion per sweep so
    far) plus its length at the sweep axis's maximum velocity — a whole plane against one of
    its halves."""
    from scipy.spatial import cKDTree

    from acquisition.designs.adaptive_model import round_significant, valid_samples
    from acquisition.scans.fly import SWEEP_JOINT
    from drivers.kinematics import classify

    ok, f = valid_samples(samples)
    sigma = np.asarray(samples.brdf.sigma, dtype=np.float64)
    sigma = np.where(np.isfinite(sigma), sigma, 0.0)[ok]
    r = np.asarray(recon.loo_residuals(), dtype=np.float64)
    e = np.cos(np.radians(samples.theta_i[ok])) ** 2 * np.where(np.isfinite(r), np.maximum(r**2 - sigma**2, 0.0), 0.0)
    xs = _embed(campaign, warp, samples.phi_i[ok], samples.theta_i[ok], samples.phi_o[ok], samples.theta_o[ok], True)
    n = len(e)
    copies = len(xs) // n
    es = np.tile(e, copies)
    groups = np.tile(path_ids(samples)[ok], copies)
    tree = cKDTree(xs)
    # δ_j: how far sample j's path-out prediction reached (the nearest sample of another path)
    kk = min(PATH_OUT_NEIGHBOURS, len(xs))
    dj, nj = tree.query(xs[:n], k=kk)
    dj, nj = dj.reshape(n, kk), nj.reshape(n, kk)
    other = groups[nj] != groups[:n, None]
    first = np.where(other.any(axis=1), np.argmax(other, axis=1), kk - 1)
    delta = np.tile(dj[np.arange(n), first], copies)
    taken = {replace(s, half=h).key() for s in taken_sweeps for h in ((0, 1, -1) if s.half == 0 else (s.half,))}
    cands = [s for s in candidate_sweeps(campaign, rig) if s.key() not in taken]
    (p_i, t_i, p_o, t_o), which = sweep_configurations(campaign, rig, cands, CANDIDATE_POINT_DEG)
    reason, _ = classify(rig.kinematics, rig.geometry, rig.limits, p_i, t_i, p_o, t_o)
    keep = np.asarray(reason) == 0
    p_i, t_i, p_o, t_o, which = p_i[keep], t_i[keep], p_o[keep], t_o[keep], which[keep]
    xc = _embed(campaign, warp, p_i, t_i, p_o, t_o, False)
    k = min(ERROR_NEIGHBOURS, len(xs))
    dist, nn = tree.query(xc, k=k)
    dist, nn = dist.reshape(len(xc), k), nn.reshape(len(xc), k)
    density = es[nn].mean(axis=1)
    density = round_significant(density + DENSITY_FLOOR * float(density.mean()))
    reach = round_significant(np.maximum(delta[nn].mean(axis=1), 1e-9))
    d = round_significant(dist[:, 0])
    # beyond it the cap holds anyway
    radius = GAIN_CAP ** (1.0 / GAIN_POWER) * float(reach.max()) if len(reach) else 1.0
    chosen: list[int] = []
    alive = np.ones(len(cands), dtype=bool)
    alive[np.setdiff1d(np.arange(len(cands)), np.unique(which))] = False
    length = np.bincount(which, minlength=len(cands)) * CANDIDATE_POINT_DEG
    cost = move_s + length / float(rig.axes[SWEEP_JOINT].max_velocity_deg_s)
    halves = {}
    index = {c.key(): k for k, c in enumerate(cands)}
    for k, c in enumerate(cands):
        if c.half == 0:
            halves[k] = [index[h] for h in (replace(c, half=1).key(), replace(c, half=-1).key()) if h in index]
    # the new points of a chosen sweep reduce the distances of candidate points near them
    for _ in range(min(count_max, int(alive.sum()))):
        gain_pt = d**2 if spread else density * np.minimum(GAIN_CAP, (d / reach) ** GAIN_POWER)
        gain = round_significant(np.bincount(which, weights=gain_pt, minlength=len(cands)) / cost)
        gain[~alive] = -1.0
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        chosen.append(best)
        alive[best] = False
        alive[halves.get(best, [])] = False  # a whole plane: its halves are flown
        mine = np.flatnonzero(which == best)
        if len(mine):
            dd, _ = cKDTree(xc[mine]).query(xc, distance_upper_bound=np.inf if spread else radius)
            d = np.minimum(d, round_significant(np.where(np.isfinite(dd), dd, np.inf)))
    return [cands[k] for k in chosen], density, d


def next_fly_stage(campaign, rig, samples, stages, final: dict | None = None):
    """The next stage (a :class:`acquisition.designs.adaptive_fly.FlyStage`) and its fly plan, or
    None when the budget is spent or the target error reached — a pure function of the
    measured samples, the campaign, the rig and the stages so far (module notes). ``final``:
    filled with :func:`assess_fly`'s result when deciding that no stage follows needed the
    reconstruction of all samples (the target reached)."""
    from acquisition.designs.adaptive_model import valid_samples
    from acquisition.designs.adaptive_stages import (
        MIN_STAGE_FRACTION,
        budget_left,
        fit_lobe,
        lobe_warp,
        region_estimate,
    )

    d = campaign.design
    budget, remaining, stage_s = budget_left(campaign, stages)
    if remaining < MIN_STAGE_FRACTION * stage_s:
        log.info("adaptive fly: %.0f s of the %.0f s budget left, less than %.0f %% of a stage: done", remaining,
                 budget, 100 * MIN_STAGE_FRACTION)
        return None
    number = len(stages)
    fit = fit_lobe(samples)
    warp = lobe_warp(fit, d.lobe_weight)
    ok, _ = valid_samples(samples)
    if ok.sum() < 2 * ERROR_NEIGHBOURS:
        log.warning("adaptive fly: %d valid samples, too few to place a stage: done", int(ok.sum()))
        return None
    recon = reconstruct_grouped(campaign, samples, fit, warp)
    est = region_estimate(campaign, samples, warp, recon)
    error = {"loo": est.loo, "regions": est.regions}
    log.info("adaptive fly: after stage %d, %d samples: path-out error estimate %.3g (regions), %.3g (LOO)",
             number - 1, int(ok.sum()), est.regions, est.loo)
    if d.target_error is not None and est.regions <= d.target_error:
        log.info("adaptive fly: the error estimate %.3g reached the target %.3g: done", est.regions, d.target_error)
        if final is not None:  # what assess_fly would return: the same fit, reconstruction and estimate
            final.update(samples=int(ok.sum()), fit=fit, error_estimate=error, brdf=recon)
        return None
    share = (d.first_stage_fraction if number == 1 else d.stage_fraction) * budget
    share = min(share, remaining)
    if remaining - share < MIN_STAGE_FRACTION * stage_s:
        share = remaining
    taken = [s for st in stages for s in st.sweeps]
    per = max(sum(st.planned_s for st in stages) / max(sum(len(st.sweeps) for st in stages), 1), 1.0)
    spread = number == 1
    move = sum(st.estimate.get("motion_s", 0.0) for st in stages) / max(sum(len(st.sweeps) for st in stages), 1)
    order, _, _ = _choose(campaign, rig, samples, warp, recon, taken,
                          min(MAX_SWEEPS_PER_STAGE, int(3 * share / per) + 8), spread, max(move, float(rig.settle_s)))
    if not order:
        log.info("adaptive fly: no candidate sweep would lower the error estimate: done")
        return None
    base = max(st.index_base + st.n_configurations for st in stages)
    why = "spread farthest from the data (lobe-warped)" if spread else "where the path-out error is largest"
    note = (f"{{}} sweeps {why} ({{}} within 5° of the specular plane); velocity from the fit (roughness "
            f"{fit['roughness'] if fit else None})")

    def make(count):
        sw = order[:count]
        near = sum(1 for s in sw if abs(s.psi) <= 5.0)
        return fly_stage(campaign, rig, sw, number, "spread" if spread else "refine", base, fit, error,
                         note.format(len(sw), near))

    count = max(1, min(len(order), int(share / per)))
    stage, fly = make(count)
    for _ in range(6):  # rescale the count to the share (deterministic)
        if stage.planned_s <= share and (stage.planned_s >= 0.95 * share or count == len(order)):
            break
        new = max(1, min(len(order), int(count * share / max(stage.planned_s, 1e-9))))
        if new == count:
            new = max(1, count - 1) if stage.planned_s > share else min(len(order), count + 1)
        if new == count:
            break
        count = new
        stage, fly = make(count)
    while stage.planned_s > share and count > 1:
        count -= max(1, count // 30)
        stage, fly = make(count)
    if stage.planned_s > share:
        log.info("adaptive fly: not one sweep fits the %.0f s left: done", share)
        return None
    return stage, fly


def assess_fly(campaign, samples) -> dict:
    """The grouped reconstruction of all samples and the data's error estimate:
    ``{"samples", "fit", "error_estimate": {"loo", "regions"}, "brdf"}``."""
    from acquisition.designs.adaptive_stages import assess

    return assess(campaign, samples, reconstruct_grouped)


def _decide(campaign, rig, samples, stages) -> tuple[FlyStage | None, dict | None]:
    final: dict = {}
    got = next_fly_stage(campaign, rig, samples, stages, final)  # looked up when called: tests replace it
    return (got[0], None) if got is not None else (None, final or assess_fly(campaign, samples))


def _describe(stage: FlyStage, fly) -> str:
    return (f"adaptive fly stage {stage.number} ({stage.kind}): {len(stage.sweeps)} sweeps, {stage.readings} "
            f"readings, {stage.planned_s:.0f} s planned")


#: The adaptive design's stage policy, flown: the pilot sweeps, the growing fly plan, the next
#: stage's sweeps from the data, the grouped assessment; no fast study (its sweeps are
#: simulated by the runner, acquisition.study.simulated_runs.staged_study). Journal records:
#: ``adaptive_fly_stage_NNN`` (:meth:`acquisition.designs.adaptive_fly.FlyStage.to_record`) and
#: ``adaptive_fly_final``.
ADAPTIVE_FLY_STAGES = StagePolicy("adaptive_fly_stage_{:03d}", "adaptive_fly_final", pilot_fly_stage,
                                  FlyStage.from_record, build_fly_plan, _decide, assess_fly,
                                  lambda campaign, rig: None, _describe)
