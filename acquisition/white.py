"""White references: how the white standard gets into the beam (``[reference] white_mode``).

A white step measures the white configuration (``white_config_deg``) with the standard in
the sample's place. Who puts it there is a strategy:

- ``swap``: the simulated world swaps its sample for a white Lambertian (simulated benches
  only, and their default);
- ``changer``: the rig's sample changer (``[axes.sample_changer]`` and ``[changer]``) turns
  to ``white_deg`` with the arms, the standard is measured, the changer turns back to
  ``sample_deg``. Every committed row leaves the changer at the sample, and every run starts
  by turning it there, so a run killed anywhere resumes with the sample in the beam;
- ``operator``: for each white the arms park and the operator is prompted to mount the
  standard (Enter when done), the white is measured, the arms park and the operator is
  prompted to remount the sample. What is mounted is journalled (meta ``white_standard``:
  ``sample`` or ``standard``) before each prompt is answered on, so a run killed between the
  prompts resumes at the right one: the standard still mounted, the white is measured (again,
  if it was not committed) or the remount is asked for first. The prompt is a callable
  ``prompt(action, message)`` (``action`` "standard" or "sample"); the default reads Enter on
  the terminal, and without one (stdin not a TTY) the run refuses to start. On a simulated
  bench (a dry run) the operator is not asked: the world swaps its sample.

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

BUILT = ("changer", "operator", "swap")

#: The journal meta entry saying what is mounted in operator mode.
MOUNTED = "white_standard"


def terminal_prompt(action: str, message: str) -> None:
    """Say ``message`` on the terminal and wait for Enter."""
    input(f"{message} — press Enter when done: ")


def has_world(rig: RigConfig, simulate: bool) -> bool:
    """Whether ``open_bench(rig, simulate=simulate)`` builds a simulated world."""
    return simulate or any(b.driver == "simulated" for b in rig.buses.values()) or \
        (rig.detector is not None and rig.detector.driver.startswith("simulated")) or \
        (rig.light is not None and rig.light.driver == "simulated")


def check_white_mode(campaign: Campaign, rig: RigConfig, simulate: bool, prompt=None) -> str | None:
    """The white mode this run uses (None: no white references); raises ValueError (one line)
    when the campaign and the rig cannot measure a white. ``prompt``: operator mode's prompt
    (None: the terminal's, which needs stdin to be a TTY)."""
    if not campaign.white_every_s:
        return None
    mode = campaign.white_mode
    world = has_world(rig, simulate)
    if mode is None:
        if not world:
            raise ValueError(f"{campaign.path}: reference.white_every_s: {NO_MODE}")
        return "swap"
    if mode not in BUILT:
        raise ValueError(f"{campaign.path}: reference.white_mode: {mode!r} is not built yet; use \"changer\" or "
                         "\"operator\"")
    if mode == "operator" and world:
        return "swap"  # a dry run: nobody to ask
    if mode == "operator" and prompt is None:
        import sys

        if not sys.stdin.isatty():
            raise ValueError(f"{campaign.path}: reference.white_mode: \"operator\" prompts on the terminal to mount "
                             "the white standard, but stdin is not a terminal; run it from one, or use \"changer\" "
                             "(a sample changer axis) or \"calibration\" (a white calibration measured beforehand)")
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

    def before(self, bench, step) -> None:
        """Before each step (references included), outside its retries."""

    def after(self, bench, step) -> None:
        """After each step's row is committed."""

    def finish(self, bench) -> None:
        """After the last step (also when a resumed run finds nothing left to measure)."""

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


class OperatorWhite(NoWhite):
    """The operator mounts the standard when prompted, and the sample back after."""

    def __init__(self, journal, prompt, move_timeout_s: float):
        self.journal, self.prompt, self.timeout_s = journal, prompt, move_timeout_s

    @property
    def mounted(self) -> str:
        return self.journal.meta().get(MOUNTED, "sample")

    def _ask(self, bench, action: str, message: str) -> None:
        bench.axes.park(self.timeout_s)  # the arms out of the operator's way
        self.prompt(action, message)
        self.journal.set_meta(MOUNTED, action)  # said only once the operator said done

    def before(self, bench, step) -> None:
        if step.kind == "white" and self.mounted == "sample":
            self._ask(bench, "standard", f"mount the white standard in the sample's place (white {step.ordinal})")
        elif step.kind != "white" and self.mounted == "standard":
            self._ask(bench, "sample", "remount the sample in place of the white standard")

    def after(self, bench, step) -> None:
        if step.kind == "white":
            self._ask(bench, "sample", "remount the sample in place of the white standard")

    def finish(self, bench) -> None:
        if self.mounted == "standard":  # killed at the last remount prompt
            self._ask(bench, "sample", "remount the sample in place of the white standard")


def white_strategy(campaign: Campaign, rig: RigConfig, bench, move_timeout_s: float, *, journal=None, prompt=None):
    """The strategy for this campaign on this (open) bench."""
    mode = check_white_mode(campaign, rig, bench.world is not None, prompt)
    if mode is None:
        return NoWhite()
    if mode == "changer":
        return ChangerWhite(rig, move_timeout_s)
    if mode == "operator":
        return OperatorWhite(journal, prompt or terminal_prompt, move_timeout_s)
    return SwapWhite(campaign.white_reflectance)
