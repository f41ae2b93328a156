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
  bench (a dry run) the operator is not asked: the world swaps its sample;
- ``calibration``: no standard during the run. The absolute scale is a white calibration
  measured beforehand on this rig with the standard mounted (:func:`measure_white_level`,
  ``gonio calibrate radiometric white --rig``; :mod:`calibration.white_level`), given to the
  run among its calibrations; each white step measures ``white_config_deg`` on the sample
  itself and journals it as a ``drift`` row, which processing uses to carry the calibration's
  level along the lamp's drift. Nothing to mount, nothing to resume but the cadence. A dry run
  needs a (simulated) white calibration too (``--simulate`` with the calibration command), so
  that it processes like the real run.

A real bench (no simulated world) with white references and no mode refuses to start
(:func:`check_white_mode`), before anything is written into the folder.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager

from acquisition.campaign import Campaign
from drivers.rig import RigConfig

log = logging.getLogger(__name__)

#: The one-line refusal of a real bench without a way to measure a white.
NO_MODE = ("a real bench needs a way to put the white standard in the beam: set [reference] white_mode in the "
           "campaign to \"changer\" (a sample changer axis in the rig), \"operator\" (mount it by hand when "
           "prompted) or \"calibration\" (a white calibration measured beforehand, drift followed on the sample)")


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


def check_white_mode(campaign: Campaign, rig: RigConfig, simulate: bool, prompt=None, white=None) -> str | None:
    """The white mode this run uses (None: no white references); raises ValueError (one line)
    when the campaign and the rig cannot measure a white. ``prompt``: operator mode's prompt
    (None: the terminal's, which needs stdin to be a TTY); ``white``: the white calibration
    among the run's calibrations (:class:`calibration.flatfield.WhiteReference`), which
    ``"calibration"`` needs with a level measured on this rig's detector."""
    if not campaign.white_every_s:
        return None
    mode = campaign.white_mode
    world = has_world(rig, simulate)
    if mode is None:
        if not world:
            raise ValueError(f"{campaign.path}: reference.white_every_s: {NO_MODE}")
        return "swap"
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
    if mode == "calibration":
        _check_level(campaign, rig, world, white)
    if mode == "changer" and rig.changer is None:
        raise ValueError(f"{campaign.path}: reference.white_mode: \"changer\" needs a sample changer in the rig "
                         f"{rig.path} ([axes.sample_changer] and [changer] with sample_deg and white_deg)")
    return mode


def _check_level(campaign: Campaign, rig: RigConfig, world: bool, white) -> None:
    from calibration.white_level import detector_identity

    where = f"{campaign.path}: reference.white_mode: \"calibration\""
    if white is None or white.level is None:
        found = "" if white is None else f" (white calibration {white.id} holds a reflectance, no measurement)"
        raise ValueError(f"{where} needs the white standard's reading measured on this rig beforehand{found}: "
                         f"mount the standard, run `gonio calibrate radiometric white --rig {rig.path} "
                         f"--campaign {campaign.path} --reflectance R`" + (" --simulate" if world else "") +
                         ", then give the file to the run with --calibration WHITE.toml")
    if rig.detector is not None and white.level.detector != detector_identity(rig.detector, world):
        raise ValueError(f"{where}: white calibration {white.id} was measured with {white.level.detector}, this run's "
                         f"detector is {detector_identity(rig.detector, world)}; measure it again with this detector")


class NoWhite:
    """No white references (``white_every_s = 0``)."""

    #: The journal's row kind of a white step.
    kind = "white"

    def prepare(self, bench) -> None:
        pass

    def before(self, bench, step) -> None:
        """Before each step (references included), outside its retries."""

    def after(self, bench, step) -> None:
        """After each step's row is committed."""

    def finish(self, bench) -> None:
        """After the last step (also when a resumed run finds nothing left to measure)."""

    def targets(self, targets: dict[str, float], kind: str) -> dict[str, float]:
        """The axes' targets of a step of ``kind`` (the arms' joints given)."""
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
        with bench.white_in_place(self.reflectance, ordinal):
            yield


class CalibratedWhite(NoWhite):
    """The sample's own reading at the white configuration, to follow the lamp: the absolute
    scale is the white calibration's level (module notes); nothing is swapped."""

    kind = "drift"


class ChangerWhite(NoWhite):
    """The rig's sample changer: the standard turned into the beam, the sample turned back."""

    def __init__(self, rig: RigConfig, move_timeout_s: float):
        if rig.changer is None:  # check_white_mode refuses "changer" on such a rig first
            raise ValueError(f"{rig.path}: a changer white reference needs [axes.sample_changer] and [changer]")
        self.changer, self.timeout_s = rig.changer, move_timeout_s

    def prepare(self, bench) -> None:
        """The sample in the beam before anything is measured (a resumed run may find the
        changer anywhere)."""
        bench.axes.move({self.changer.axis: self.changer.sample_deg}, self.timeout_s)

    def targets(self, targets: dict[str, float], kind: str) -> dict[str, float]:
        # moves with the arms; on a sample step it stays at the sample, and the row says so
        return {**targets, self.changer.axis: self.changer.white_deg if kind == "white" else self.changer.sample_deg}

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


def white_strategy(campaign: Campaign, rig: RigConfig, bench, move_timeout_s: float, *, journal=None, prompt=None,
                   white=None):
    """The strategy for this campaign on this (open) bench; ``white``: the run's white calibration."""
    mode = check_white_mode(campaign, rig, bench.world is not None, prompt, white)
    if mode is None:
        return NoWhite()
    if mode == "calibration":
        return CalibratedWhite()
    if mode == "changer":
        return ChangerWhite(rig, move_timeout_s)
    if mode == "operator":
        return OperatorWhite(journal, prompt or terminal_prompt, move_timeout_s)
    return SwapWhite(campaign.white_reflectance)


def measure_white_level(bench, campaign: Campaign, white, readings: int = 10, *, move_timeout_s: float = 300.0):
    """The white standard's reading at the campaign's ``white_config_deg`` on an open bench
    (the standard mounted; a simulated bench puts a white Lambertian of ``white``'s
    reflectance there): ``readings`` meter readings (a camera: capture sets of the
    campaign's exposures, reduced to ROI rates), and as many with the light off when the
    campaign takes darks. The arms park afterwards, for the operator to mount the sample.
    Returns a :class:`calibration.white_level.WhiteLevel`."""
    import tempfile
    from pathlib import Path

    import numpy as np

    from acquisition.run.captures import read_timeout_s, set_integration, store_capture
    from acquisition.run.journal import utc_now
    from acquisition.run.schedule import takes_darks
    from calibration.white_level import WhiteLevel, detector_identity
    from drivers.kinematics import solve_joints
    from drivers.roles import Camera

    rig, det = bench.rig, bench.detector
    if det is None or bench.axes is None:
        raise ValueError(f"{rig.path}: measuring the white level needs the rig's arms and its detector")
    if readings < 2:
        raise ValueError(f"--readings {readings}: at least 2 (the level's standard error comes from their spread)")
    camera = isinstance(det, Camera)
    integration = set_integration(det, campaign)
    exposures = campaign.exposures_s if camera else (integration or campaign.exposures_s[0],)
    joints, _ = solve_joints(rig.kinematics, *campaign.white_config_deg, rig.limits)

    def read_all(scratch: Path, tag: str) -> tuple[np.ndarray, str]:
        if not camera:
            values = [det.read(read_timeout_s(exposures[0], False)) for _ in range(readings)]
            return np.array([v.value for v in values], dtype=float), values[0].unit
        from processing.captures import capture_rate

        files = [str(store_capture(det.capture(e, read_timeout_s(e, True)), scratch / f"{tag}_e{k}_r{r}", bench))
                 for k, e in enumerate(exposures) for r in range(readings)]
        got = capture_rate(files, exposures, readings)
        if got.problems or not np.all(np.isfinite(got.rates)):
            raise ValueError(f"white level: {'; '.join(got.problems) or 'no usable rate'}: the standard's captures are "
                             "saturated or unreadable; use shorter exposures")
        return got.rates, "normalized/s"

    world = bench.world
    # a dry run: the simulator's white standard on the holder
    rho = min(float(np.asarray(white(campaign.white_config_deg[1], campaign.white_config_deg[3]))), 1.0)
    try:
        with bench.white_in_place(rho), tempfile.TemporaryDirectory(prefix="gonio-white-") as scratch:
            bench.light.on(10.0)
            bench.axes.move({k: float(v) for k, v in joints.items()}, move_timeout_s)
            lit, unit = read_all(Path(scratch), "white")
            dark = np.zeros(0)
            if takes_darks(campaign, rig):
                with bench.light_off():
                    dark, _ = read_all(Path(scratch), "dark")
    finally:
        try:  # out of the way, for the operator to mount the sample
            bench.axes.park(move_timeout_s)
        except Exception as exc:  # an error of the measurement matters more
            log.error("could not park the arms: %s", exc)

    def mean_sem(v):
        return (float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v)))) if len(v) else (0.0, 0.0)

    (w, w_sem), (d, d_sem) = mean_sem(lit), mean_sem(dark)
    return WhiteLevel(campaign.white_config_deg, w, w_sem, d, d_sem, unit,
                      detector_identity(rig.detector, world is not None), tuple(float(e) for e in exposures),
                      readings, utc_now())
