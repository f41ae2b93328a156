"""A fast simulation path for studies: a plan's photocell readings and BRDF values, no journal.

``gonio tradeoff`` and other studies simulate whole campaigns many times. The simulated
runner (:class:`acquisition.runner.Runner` on a simulated bench) spends most of its time on
per-sample journal durability and on one scalar photocell evaluation per reading, neither
of which a study needs. :func:`simulate_plan` produces the readings the runner would:

- the same step sequence: a dark before sample 0 and every ``dark_every`` samples (unless
  the detector is dark-corrected), a white reference at the start, whenever
  ``white_every_s`` of hardware time has passed (decided as the runner decides, from the
  clock after the step before) and at the end; ``exposures × repeats`` readings per step;
- at the same virtual times and arm positions: the moves go through the simulated world's
  own axis group (:class:`simulator.devices.SimulatedAxisGroup`: trapezoid profiles, settle
  time, joints as the world carries them), the light through :class:`SimulatedLight` (the
  lamp's warm-up restarts after a dark), each reading takes the photocell's integration plus
  readout time, the white standard is the world's own reference sample
  (:meth:`World.reference_in_place`, its own noise seed);
- with the same physics and noise: the mean current of every reading from
  :func:`simulator.photocell.photocurrent_a` (the aperture integral, computed once per
  configuration and broadcast over the step's readings), the lamp's
  :meth:`~simulator.devices.LampModel.intensity` at each reading's start, the noise from
  :func:`simulator.photocell.noisy_current_a` keyed by (seed, configuration, repeat index)
  exactly as :class:`SimulatedPhotocell` counts its visits, then the meter's ranging
  (:func:`simulator.photocell.meter_reading_a`).

The noise is counter-based (:mod:`simulator.noise`), so the readings — and the f_r reduced
from them with :func:`processing.photocell.photocell_brdf` as :func:`acquisition.reduce.load_samples`
does — equal a simulated run's bit for bit (``tests/simulator/test_study.py``). The
physics is vectorized over configurations; only the schedule (moves, clock) is walked step
by step through the world's devices, which is cheap. ``benchmarks/bench_designs.py``
measures the speed against the simulated runner.

Supported: photocell rigs simulated as ``open_bench(rig, simulate=True)`` builds them, with
white references swapped in by the world (``white_mode`` unset, ``"swap"`` or
``"operator"``, which a dry run swaps too) or none. Refused with :class:`UnsupportedStudy`
(a ``ValueError``; the caller may fall back to the runner): cameras, sample changers,
collision boxes (the guard may split moves), ``white_mode = "calibration"`` / ``"changer"``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from drivers.errors import DeviceTimeoutError
from processing.photocell import PhotocellBRDF, ReferenceSeries, photocell_brdf

from .bench import photocell_model, simulated_world
from .devices import SimulatedAxisGroup, SimulatedLight
from .photocell import meter_reading_a, noisy_current_a, photocurrent_a

__all__ = ["StudyRun", "UnsupportedStudy", "simulate_plan", "MOVE_TIMEOUT_S"]

#: The runner's move timeout [s] (acquisition.runner.MOVE_TIMEOUT_S): a longer move faults there.
MOVE_TIMEOUT_S = 300.0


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


def _takes_darks(campaign, rig) -> bool:
    # acquisition.planner.takes_darks (the simulator may not import acquisition)
    return bool(campaign.dark_every) and not (rig.detector and rig.detector.options.get("dark_corrected", False))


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
    axes = SimulatedAxisGroup(world)
    light = rig.light
    switchable = light is None or light.driver != "always-on"
    if light is not None and light.driver == "simulated":
        switchable = bool(light.options.get("switchable", True))
    darks_on = _takes_darks(campaign, rig)
    if darks_on and not switchable:
        raise ValueError(f"{campaign.path}: reference.dark_every: the rig's light cannot be switched off")
    lamp = SimulatedLight(world, switchable=switchable)
    cell = replace(photocell_model(rig), integration_s=float(campaign.exposures_s[0]))  # the runner's set_integration
    per_step = len(campaign.exposures_s) * campaign.repeats
    duration = cell.integration_s + cell.readout_s
    clock = world.clock
    lamp.on(10.0)
    from drivers.kinematics import solve_joints

    white_joints, _ = solve_joints(rig.kinematics, *campaign.white_config_deg, rig.limits)
    white_targets = {k: float(v) for k, v in white_joints.items()}
    names = list(plan.joints)
    targets = np.stack([np.asarray(plan.joints[k], dtype=float) for k in names], axis=1) if names else np.zeros((len(plan), 0))

    # the schedule, step by step through the world's own devices: per step its kind, its
    # start time, and per reading the configuration, light, seed, noise index and start time
    kinds, ordinals, t_start = [], [], []
    r_config, r_light, r_seed, r_index, r_t, r_since = [], [], [], [], [], []
    visit, index = (-1, None), 0

    def move(target: dict) -> None:
        try:
            axes.move(target, MOVE_TIMEOUT_S)
        except DeviceTimeoutError as exc:
            raise ValueError(f"fast study path: {exc}; the simulated runner would fault there") from None

    def read() -> None:
        nonlocal visit, index
        config = world.configuration_deg()
        for _ in range(per_step):
            key = (world.moves, config, world.light_on, world.sample.seed)  # SimulatedPhotocell.current_a's visit
            if key != visit:
                visit, index = key, 0
            r_config.append(config)
            r_light.append(world.light_on)
            r_seed.append(world.sample.seed)
            r_index.append(index)
            r_t.append(clock.now())
            r_since.append(world.light_on_since_s)
            index += 1
            clock.sleep(duration)

    def step(kind: str, ordinal: int) -> None:
        kinds.append(kind)
        ordinals.append(ordinal)
        t_start.append(clock.now())
        if kind == "white":
            with world.reference_in_place(campaign.white_reflectance, ordinal):
                move(white_targets)
                read()
        elif kind == "sample":
            move(dict(zip(names, (float(v) for v in targets[ordinal]))))
            read()
        else:  # a dark: where the arms stand, the light off and on again (Bench.light_off)
            lamp.off()
            read()
            lamp.on(10.0)

    n, last_white = len(plan), None
    for i in range(n):  # Runner.steps_from
        if darks_on and i % campaign.dark_every == 0:
            step("dark", i)
        if last_white is None or clock.now() - last_white >= campaign.white_every_s:
            step("white", i)
            last_white = clock.now()
        step("sample", i)
    if n > 0:
        step("white", n)
    hardware_s = clock.now()

    # the physics, vectorized: one aperture integral per step, broadcast over its readings
    kinds_a = np.array(kinds)
    config = np.array(r_config, dtype=float).reshape(len(kinds), per_step, 4)
    t_r = np.array(r_t).reshape(len(kinds), per_step)
    since = np.array(r_since).reshape(len(kinds), per_step)
    light_on = np.array(r_light).reshape(len(kinds), per_step)
    mean = np.empty((len(kinds), per_step))
    # World.irradiance_w_m2 at each reading's start (the lamp's intensity is vectorized)
    irradiance = np.where(light_on, world.lamp.intensity(t_r, since) / world.geometry.light_distance_m**2, 0.0)
    for kind, model in (("sample", world.sample.model), ("dark", world.sample.model),
                        ("white", world.reference_sample(campaign.white_reflectance).model)):
        sel = kinds_a == kind
        if not sel.any():
            continue
        c = config[sel, 0, :]  # the arms do not move within a step
        # (readings, steps): each reading's irradiance against its step's integral
        mean[sel] = photocurrent_a(model, world.geometry, cell, *c.T, irradiance[sel].T).T
    cfg = config.reshape(-1, 4)
    current = noisy_current_a(mean.ravel(), cell, np.array(r_seed, dtype=np.int64), *cfg.T, index=np.array(r_index))
    value, rng, over = meter_reading_a(current, cell.range_a)
    if np.any(over):
        raise ValueError(f"fast study path: a reading over the meter's range (> {float(np.max(rng)):g} A); "
                         "the simulated runner would fault there")
    values = value.reshape(len(kinds), per_step)

    # the reduction, as acquisition.reduce.load_samples does it for a photocell journal
    t_start_a, ordinals_a = np.array(t_start), np.array(ordinals)
    is_s, is_w, is_d = kinds_a == "sample", kinds_a == "white", kinds_a == "dark"
    whites = ReferenceSeries.from_repeats(t_start_a[is_w], values[is_w])
    darks = ReferenceSeries.from_repeats(t_start_a[is_d], values[is_d]) if is_d.any() else None
    order = ordinals_a[is_s]
    phi_i, theta_i = plan.phi_i[order], plan.theta_i[order]
    phi_o, theta_o = plan.phi_o[order], plan.theta_o[order]
    t_s, readings = t_start_a[is_s], values[is_s]
    w = campaign.white_config_deg
    brdf = photocell_brdf(readings, t_s, theta_i, darks=darks, whites=whites, white_reflectance=campaign.white_reflectance,
                          white_brf=None, white_theta_i_deg=w[1], white_theta_o_deg=w[3])
    return StudyRun(np.asarray(phi_i, dtype=float), np.asarray(theta_i, dtype=float), np.asarray(phi_o, dtype=float),
                    np.asarray(theta_o, dtype=float), t_s, readings, brdf, whites, darks, float(hardware_s),
                    bool(campaign.isotropic), bool(campaign.reciprocal))
