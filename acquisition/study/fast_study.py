"""A fast simulation path for studies: a plan's photocell readings and BRDF values, no journal.

``gonio tradeoff`` and other studies simulate whole campaigns many times. The simulated
runner (:class:`acquisition.run.runner.Runner` on a simulated bench) spends most of its time on
per-sample journal durability and on one scalar photocell evaluation per reading, neither
of which a study needs. :func:`simulate_plan` produces the readings the runner would:

- the same step sequence: a dark before sample 0 and every ``dark_every`` samples (unless
  the detector is dark-corrected), a white reference at the start, whenever
  ``white_every_s`` of hardware time has passed (decided as the runner decides, from the
  clock after the step before) and at the end; ``exposures × repeats`` readings per step;
- at the same virtual times and arm positions: each move as
  :meth:`simulator.devices.SimulatedAxisGroup.move` makes it (the slowest axis's trapezoid
  time from :mod:`drivers.motion` plus the settle time; each joint moved from where it
  stands by :func:`drivers.motion.trapezoid_position`), each reading the photocell's
  integration plus readout time, added in order as the virtual clock adds them; the lamp's
  warm-up restarting after each dark (:class:`SimulatedLight`); the white standard the
  world's own reference sample (:meth:`World.reference_sample`, its own noise seed);
- with the same physics and noise: the mean current of every reading from
  :func:`simulator.photocell.photocurrent_a` (the aperture integral, computed once per
  configuration and broadcast over the step's readings), the lamp's
  :meth:`~simulator.devices.LampModel.intensity` at each reading's start, the noise from
  :func:`simulator.photocell.noisy_current_a` keyed by (seed, configuration, repeat index)
  exactly as :class:`SimulatedPhotocell` counts its visits, then the meter's ranging
  (:func:`simulator.photocell.meter_reading_a`).

The noise is counter-based (:mod:`simulator.noise`), so the readings — and the f_r reduced
from them with :func:`processing.photocell.photocell_brdf` as :func:`acquisition.reduction.reduce.load_samples`
does — equal a simulated run's bit for bit (``tests/simulator/test_study.py``). Everything
is vectorized: the physics over configurations, the schedule over windows of steps between
white references (:class:`_Schedule`; the white cadence depends on the clock, so each window
ends where the next white falls due). ``benchmarks/bench_designs.py`` measures the speed
against the simulated runner (~25-30× on the demo campaign).

Supported: photocell rigs simulated as ``open_bench(rig, simulate=True)`` builds them, with
white references swapped in by the world (``white_mode`` unset, ``"swap"`` or
``"operator"``, which a dry run swaps too). Refused with :class:`UnsupportedStudy`
(a ``ValueError``; the caller may fall back to the runner): cameras, sample changers,
collision boxes (the guard may split moves), ``white_mode = "calibration"`` / ``"changer"``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from acquisition.run.schedule import MOVE_TIMEOUT_S, dark_mask, takes_darks, white_due
from processing.photocell import PhotocellBRDF, ReferenceSeries, photocell_brdf
from simulator.bench import photocell_model, simulated_world
from simulator.photocell import meter_reading_a, noisy_current_a, photocurrent_a

__all__ = ["StudyRun", "UnsupportedStudy", "simulate_plan"]


class UnsupportedStudy(ValueError):
    """The fast path cannot reproduce this rig or campaign's run (module notes)."""


@dataclass(frozen=True)
class StudyRun:
    """The readings of a simulated plan and their BRDF values.

    Angles [deg] are the plan's (as the journal's rows hold them); ``t_s`` the hardware time
    each sample's step started (before its move), as the journal's ``t_start_s``.
    """

    phi_i: np.ndarray
    theta_i: np.ndarray
    phi_o: np.ndarray
    theta_o: np.ndarray
    t_s: np.ndarray
    readings: np.ndarray  # (n, exposures × repeats) [A]
    brdf: PhotocellBRDF
    whites: ReferenceSeries
    darks: ReferenceSeries | None
    hardware_s: float  # the end of the last step
    isotropic: bool
    reciprocal: bool

    def __len__(self) -> int:
        return len(self.phi_i)


def _check(campaign, rig) -> None:
    from drivers.rig import CAMERA_DRIVERS

    where = f"fast study path ({rig.path})"
    if rig.detector is None:
        raise UnsupportedStudy(f"{where}: the rig has no [detector]")
    if rig.detector.driver in CAMERA_DRIVERS:
        raise UnsupportedStudy(f"{where}: a camera detector is simulated by the runner only")
    if rig.changer is not None:
        raise UnsupportedStudy(f"{where}: a sample changer is simulated by the runner only")
    if rig.geometry.collisions:
        raise UnsupportedStudy(f"{where}: collision boxes (the guard may split moves) are simulated by the runner only")
    if campaign.white_every_s and campaign.white_mode not in (None, "swap", "operator"):
        raise UnsupportedStudy(f"{where}: white_mode = {campaign.white_mode!r} is simulated by the runner only")
    if not campaign.white_every_s:
        raise ValueError(f"{campaign.path}: no white reference; absolute BRDF values need one "
                         "(set reference.white_every_s in the campaign)")


#: Step kinds of the schedule.
DARK, WHITE, SAMPLE = 0, 1, 2


class _Schedule:
    """The runner's steps on the simulated world, computed a window of steps at a time.

    What :class:`SimulatedAxisGroup.move` does per move — the slowest axis's trapezoid time
    plus the settle time, capped at the timeout, each joint moved by
    :func:`drivers.motion.trapezoid_position` from where it stands — vectorized over a window's
    moves (the joints a move starts from are the previous move's result, found by fixed-point
    iteration: exact after one or two passes); the virtual clock's sequential additions as a
    cumulative sum (``np.cumsum`` adds in order, as the clock does).
    """

    def __init__(self, plan, rig, world, per_step: int, duration: float):
        from drivers.kinematics import solve_joints

        self.plan, self.rig, self.world, self.per_step, self.duration = plan, rig, world, per_step, duration
        self.kinematics = world.kinematics
        self.all_axes = list(world.joints)
        self.names = list(plan.joints)  # the axes a step moves
        self.targets = (np.stack([np.asarray(plan.joints[k], dtype=float) for k in self.names], axis=1)
                        if self.names else np.zeros((len(plan), 0)))
        phi_i, theta_i, phi_o, theta_o = plan.campaign.white_config_deg
        white, _ = solve_joints(rig.kinematics, phi_i, theta_i, phi_o, theta_o, rig.limits)
        self.white_row = np.array([float(white[k]) for k in self.names])
        self.v = np.array([world.axes[k].max_velocity_deg_s for k in self.names], dtype=float)
        self.a = np.array([world.axes[k].max_acceleration_deg_s2 for k in self.names], dtype=float)
        self.settle = world.settle_s
        self.sample_seed = world.sample.seed
        # the state after the committed steps
        self.joints = {k: float(v) for k, v in world.joints.items()}
        self.t = world.clock.now()
        self.since = world.light_on_since_s
        self.moves = world.moves
        self.parts: list[dict] = []

    def steps(self, j0: int, j1: int, *, white: bool, only_dark: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(kinds, ordinals): [the dark of j0] if ``only_dark``; else [the white of j0], the
        sample j0 (if any), then for j0 < o < j1 [the dark of o] and the sample o."""
        if only_dark:
            return np.array([DARK]), np.array([j0])
        o = np.arange(j0 + 1, min(j1, len(self.plan)))
        dark = dark_mask(self.plan.campaign, self.rig, o)
        per = 1 + dark.astype(np.int64)  # steps per ordinal
        kinds = np.full(int(per.sum()), SAMPLE)
        ordinals = np.repeat(o, per)
        first = np.cumsum(per) - per  # the first step of each ordinal: its dark where it has one
        kinds[first[dark]] = DARK
        head_k = ([WHITE] if white else []) + ([SAMPLE] if j0 < len(self.plan) else [])
        return (np.concatenate([np.array(head_k, dtype=np.int64), kinds]),
                np.concatenate([np.full(len(head_k), j0), ordinals]))

    def run(self, steps, white_seed, commit: bool = True) -> dict:
        from drivers.kinematics import joints_to_angles
        from drivers.motion import trapezoid_position, trapezoid_time_s

        kinds, ordinals = steps
        K, ps = len(kinds), self.per_step
        is_move = kinds != DARK
        idx = np.flatnonzero(is_move)
        T = np.where((kinds[idx] == WHITE)[:, None], self.white_row[None, :],
                     self.targets[np.minimum(ordinals[idx], len(self.plan) - 1)])
        p0 = np.array([self.joints[k] for k in self.names], dtype=float)
        P = T.copy()
        el = np.zeros(0)
        prev = P
        for _ in range(len(idx) + 1):  # fixed point: each pass makes at least one more move exact
            prev = np.vstack([p0[None, :], P[:-1]]) if len(idx) else P
            delta = T - prev
            dur = np.maximum(0.0, trapezoid_time_s(delta, self.v, self.a).max(axis=1, initial=0.0)) + self.settle
            if np.any(dur > MOVE_TIMEOUT_S):
                raise ValueError(f"fast study path: a move takes {float(dur.max()):.3f} s, more than the runner's "
                                 f"timeout {MOVE_TIMEOUT_S:g} s; the simulated runner would fault there")
            el = np.minimum(dur, MOVE_TIMEOUT_S)
            new = prev + trapezoid_position(el[:, None], delta, self.v, self.a)
            if np.array_equal(new, P):
                break
            P = new
        moved = np.any(T != prev, axis=1)
        # per step: the joints after it (a dark leaves them), its move time, the moves so far
        last = np.maximum.accumulate(np.where(is_move, np.arange(K), -1))
        pos_in_moves = np.cumsum(is_move) - 1
        which = np.where(last >= 0, pos_in_moves, -1)
        joints_m = np.vstack([p0[None, :], P])[which + 1]  # row 0: the joints before the window
        inc = np.zeros((K, 1 + ps))
        inc[idx, 0] = el
        inc[:, 1:] = self.duration
        c = np.cumsum(np.concatenate([[self.t], inc.ravel()]))
        base = np.arange(K) * (1 + ps)
        t_start = c[base]
        t_r = c[base[:, None] + 1 + np.arange(ps)[None, :]]
        t_end = c[base + 1 + ps]
        counted = np.zeros(K, dtype=np.int64)  # SimulatedAxisGroup.move counts a move that changes a joint
        counted[idx[moved]] = 1
        moves = self.moves + np.cumsum(counted)
        is_dark = kinds == DARK
        last_dark = np.maximum.accumulate(np.where(is_dark, np.arange(K), -1))
        since = np.where(last_dark >= 0, t_end[np.maximum(last_dark, 0)], self.since)
        full = {k: np.full(K, v) for k, v in self.joints.items()}
        for n, k in enumerate(self.names):
            full[k] = joints_m[:, n]
        # the world's joints are the physical ones (no simulated zero errors in a fresh world)
        config = np.stack([np.asarray(a, dtype=float) * np.ones(K) for a in joints_to_angles(self.kinematics, full)],
                          axis=1)
        seeds = np.where(kinds == WHITE, 0, self.sample_seed).astype(np.int64)
        for q in np.flatnonzero(kinds == WHITE):
            seeds[q] = white_seed(int(ordinals[q]))
        out = {"kinds": kinds, "ordinals": ordinals, "t_start": t_start, "t_r": t_r, "t_end": t_end, "config": config,
               "light_on": ~is_dark, "seeds": seeds, "moves": moves, "since": since, "joints": joints_m}
        if commit:
            self.commit(out, steps, K)
        return out

    def next_white(self, out: dict, steps, every_s: float) -> int | None:
        """The ordinal of the next white (Runner.steps_from), from a window that starts with a white."""
        kinds, ordinals = steps
        last_white = out["t_end"][0]
        due = (kinds == SAMPLE) & (ordinals > ordinals[0]) & white_due(last_white, out["t_start"], every_s)
        hit = np.flatnonzero(due)
        return int(ordinals[hit[0]]) if len(hit) else None

    def commit(self, out: dict, steps, upto: int) -> None:
        if upto <= 0:
            return
        self.parts.append({k: v[:upto] for k, v in out.items()})
        q = upto - 1
        for n, k in enumerate(self.names):
            self.joints[k] = float(out["joints"][q, n])
        self.t = float(out["t_end"][q])
        self.since = float(out["t_end"][q]) if out["kinds"][q] == DARK else float(out["since"][q])
        self.moves = int(out["moves"][q])

    def result(self):
        """(kinds, ordinals, t_start, config, light_on, seeds, noise index (K, readings),
        reading start times (K, readings), lamp on since (K,)) of every committed step."""
        cat = {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}
        K, ps = len(cat["kinds"]), self.per_step
        same = np.zeros(K, dtype=bool)  # SimulatedPhotocell's visit: the repeat index carries on
        same[1:] = ((cat["moves"][1:] == cat["moves"][:-1]) & np.all(cat["config"][1:] == cat["config"][:-1], axis=1)
                    & (cat["light_on"][1:] == cat["light_on"][:-1]) & (cat["seeds"][1:] == cat["seeds"][:-1]))
        first = np.maximum.accumulate(np.where(~same, np.arange(K), 0))
        index = ((np.arange(K) - first) * ps)[:, None] + np.arange(ps)[None, :]
        return (cat["kinds"], cat["ordinals"], cat["t_start"], cat["config"], cat["light_on"], cat["seeds"], index,
                cat["t_r"], cat["since"])


def simulate_plan(plan, *, rig=None) -> StudyRun:
    """The readings and BRDF values a simulated run of ``plan`` would give (module notes).

    Parameters
    ----------
    plan : acquisition.planner.Plan
        The ordered configurations, their joint targets and the campaign.
    rig : drivers.rig.RigConfig, optional
        The rig simulated (default ``plan.rig``); its ``[sample]`` is what is measured.

    Raises
    ------
    UnsupportedStudy
        For what only the runner simulates (module notes).
    ValueError
        No white references in the campaign; a reading over the meter's range, or a move
        longer than the runner's timeout (the runner would fault there).
    """
    campaign = plan.campaign
    rig = rig if rig is not None else plan.rig
    _check(campaign, rig)
    world = simulated_world(rig)
    light = rig.light
    switchable = light is None or light.driver != "always-on"
    if light is not None and light.driver == "simulated":
        switchable = bool(light.options.get("switchable", True))
    darks_on = takes_darks(campaign, rig)
    if darks_on and not switchable:
        raise ValueError(f"{campaign.path}: reference.dark_every: the rig's light cannot be switched off")
    cell = replace(photocell_model(rig), integration_s=float(campaign.exposures_s[0]))  # the runner's set_integration
    sched = _Schedule(plan, rig, world, len(campaign.exposures_s) * campaign.repeats,
                      cell.integration_s + cell.readout_s)
    n = len(plan)
    white_seed = lambda ordinal: world.reference_sample(campaign.white_reflectance, ordinal).seed  # noqa: E731
    if n:
        if darks_on:  # dark 0 before the first white (Runner.steps_from)
            sched.run(sched.steps(0, 0, white=False, only_dark=True), white_seed)
        j, window = 0, 64
        while j < n:  # one segment per white: the white at ordinal j, then samples until the next is due
            m = min(n - j, window)
            while True:
                steps = sched.steps(j, j + m, white=True)
                out = sched.run(steps, white_seed, commit=False)
                k = sched.next_white(out, steps, campaign.white_every_s)
                if k is not None or j + m >= n:
                    break
                m = min(n - j, 2 * m)
            if k is None:
                sched.commit(out, steps, len(steps[0]))
                j = n
            else:  # up to the sample step of ordinal k (its dark, if any, included)
                sched.commit(out, steps, int(np.flatnonzero((steps[0] == SAMPLE) & (steps[1] == k))[0]))
                window = max(16, 2 * (k - j))
                j = k
        sched.run(sched.steps(n, n, white=True), white_seed)  # the white at the end
    kinds, ordinals, t_start, config, light_on, seeds, index, t_r, since = sched.result()
    hardware_s = sched.t

    # the physics, vectorized: one aperture integral per step, broadcast over its readings
    per_step = t_r.shape[1]
    mean = np.empty((len(kinds), per_step))
    # World.irradiance_w_m2 at each reading's start (the lamp's intensity is vectorized)
    lit = np.broadcast_to(light_on[:, None], t_r.shape)
    irradiance = np.where(lit, world.lamp.intensity(t_r, since[:, None]) / world.geometry.light_distance_m**2, 0.0)
    for kind, model in ((SAMPLE, world.sample.model), (DARK, world.sample.model),
                        (WHITE, world.reference_sample(campaign.white_reflectance).model)):
        sel = kinds == kind
        if not sel.any():
            continue
        c = config[sel].T  # rows φi, θi, φo, θo; the arms do not move within a step
        # (readings, steps): each reading's irradiance against its step's integral
        mean[sel] = photocurrent_a(model, world.geometry, cell, c[0], c[1], c[2], c[3], irradiance[sel].T).T
    cfg = np.repeat(config, per_step, axis=0).T
    seed_r = np.repeat(seeds, per_step)
    current = noisy_current_a(mean.ravel(), cell, seed_r, cfg[0], cfg[1], cfg[2], cfg[3], index=index.ravel())
    value, rng, over = meter_reading_a(current, cell.range_a)
    if np.any(over):
        raise ValueError(f"fast study path: a reading over the meter's range (> {float(np.max(rng)):g} A); "
                         "the simulated runner would fault there")
    values = value.reshape(len(kinds), per_step)

    # the reduction, as acquisition.reduction.reduce.load_samples does it for a photocell journal
    t_start_a, ordinals_a = t_start, ordinals
    is_s, is_w, is_d = kinds == SAMPLE, kinds == WHITE, kinds == DARK
    whites = ReferenceSeries.from_repeats(t_start_a[is_w], values[is_w])
    darks = ReferenceSeries.from_repeats(t_start_a[is_d], values[is_d]) if is_d.any() else None
    order = ordinals_a[is_s]
    phi_i, theta_i = plan.phi_i[order], plan.theta_i[order]
    phi_o, theta_o = plan.phi_o[order], plan.theta_o[order]
    t_s, readings = t_start_a[is_s], values[is_s]
    w = campaign.white_config_deg
    brdf = photocell_brdf(readings, t_s, theta_i, darks=darks, whites=whites,
                          white_reflectance=campaign.white_reflectance, white_brf=None, white_theta_i_deg=w[1],
                          white_theta_o_deg=w[3])
    return StudyRun(np.asarray(phi_i, dtype=float), np.asarray(theta_i, dtype=float), np.asarray(phi_o, dtype=float),
                    np.asarray(theta_o, dtype=float), t_s, readings, brdf, whites, darks, float(hardware_s),
                    bool(campaign.isotropic), bool(campaign.reciprocal))
