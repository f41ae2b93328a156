"""White references: how the white standard gets into the beam (``[reference] white_mode``).

A white step measures the white configuration (``white_config_deg``) with the standard in
the sample's place. Who puts it there is a strategy:

- ``swap``: the simulated world swaps its sample for a white Lambertian (simulated benches
  only, and their default);
- ``changer``: the rig's sample changer (``[axes.sample_changer]`` and ``[changer]``) turns
  to ``white_deg`` with the arms, the standard is measured, the changer turns back to
  ``sample_deg``. Every committed row leaves the changer at the sample, and every run starts
  by turning it there, so a run killed anywhere resumes with the sample in the beam.

A real bench (no simulated world) with white references and no mode refuses to start
(:func:`check_white_mode`), before anything is written into the folder.
"""

from __future__ import annotations

from contextlib import contextmanager

from drivers.rig import RigConfig

from .campaign import Campaign

#: The one-line refusal of a real bench without a way to measure a white.
NO_MODE = ("a real bench needs a way to put the white standard in the beam: set [reference] white_mode in the "
           "campaign to \"changer\" (a sample changer axis in the rig), \"operator\" (mount it by hand when "
           "prompted) or \"calibration\" (a white calibration measured beforehand, drift followed on the sample)")

BUILT = ("changer", "swap")


def has_world(rig: RigConfig, simulate: bool) -> bool:
    """Whether ``open_bench(rig, simulate=simulate)`` builds a simulated world."""
    return simulate or any(b.driver == "simulated" for b in rig.buses.values()) or \
        (rig.detector is not None and rig.detector.driver.startswith("simulated")) or \
        (rig.light is not None and rig.light.driver == "simulated")


def check_white_mode(campaign: Campaign, rig: RigConfig, simulate: bool) -> str | None:
    """The white mode this run uses (None: no white references); raises ValueError (one line)
    when the campaign and the rig cannot measure a white."""
    if not campaign.white_every_s:
        return None
    mode = campaign.white_mode
    world = has_world(rig, simulate)
    if mode is None:
        if not world:
            raise ValueError(f"{campaign.path}: reference.white_every_s: {NO_MODE}")
        return "swap"
    if mode not in BUILT:
        raise ValueError(f"{campaign.path}: reference.white_mode: {mode!r} is not built yet; use \"changer\"")
    if mode == "swap" and not world:
        raise ValueError(f"{campaign.path}: reference.white_mode: \"swap\" exists only on simulated benches "
                         "(the simulator swaps its sample); a real bench needs \"changer\"")
    if mode == "changer" and rig.changer is None:
        raise ValueError(f"{campaign.path}: reference.white_mode: \"changer\" needs a sample changer in the rig "
                         f"{rig.path} ([axes.sample_changer] and [changer] with sample_deg and white_deg)")
    return mode


class NoWhite:
    """No white references (``white_every_s = 0``)."""

    def prepare(self, bench) -> None:
        pass

    def targets(self, targets: dict[str, float]) -> dict[str, float]:
        return targets

    @contextmanager
    def standard_in_beam(self, bench, ordinal: int):
        yield


class SwapWhite(NoWhite):
    """The simulated world's sample swapped for a white Lambertian while the white is read."""

    def __init__(self, reflectance: float):
        self.reflectance = reflectance

    @contextmanager
    def standard_in_beam(self, bench, ordinal: int):
        world = bench.world
        world.sample, saved = world.reference_sample(self.reflectance, ordinal), world.sample
        try:
            yield
        finally:
            world.sample = saved


class ChangerWhite(NoWhite):
    """The rig's sample changer: the standard turned into the beam, the sample turned back."""

    def __init__(self, rig: RigConfig, move_timeout_s: float):
        self.changer, self.timeout_s = rig.changer, move_timeout_s

    def prepare(self, bench) -> None:
        """The sample in the beam before anything is measured (a resumed run may find the
        changer anywhere)."""
        bench.axes.move({self.changer.axis: self.changer.sample_deg}, self.timeout_s)

    def targets(self, targets: dict[str, float]) -> dict[str, float]:
        return {**targets, self.changer.axis: self.changer.white_deg}  # moves with the arms

    @contextmanager
    def standard_in_beam(self, bench, ordinal: int):
        try:
            yield
        finally:  # the sample back in the beam, whatever happened
            bench.axes.move({self.changer.axis: self.changer.sample_deg}, self.timeout_s)


def white_strategy(campaign: Campaign, rig: RigConfig, bench, move_timeout_s: float):
    """The strategy for this campaign on this (open) bench."""
    mode = check_white_mode(campaign, rig, bench.world is not None)
    if mode is None:
        return NoWhite()
    if mode == "changer":
        return ChangerWhite(rig, move_timeout_s)
    return SwapWhite(campaign.white_reflectance)
