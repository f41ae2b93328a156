"""Simulated devices behind the driver roles, all looking at one shared :class:`World`.

The world holds what the physical bench would: the arms' joint positions, the lamp's state,
the sample (a BRDF) and the virtual clock. Axes move it (taking the hardware time their
trapezoidal profiles need), the light switches it, the photocell reads it. Nothing sleeps
unless the clock was given a realtime ``speed``.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np

from drivers.axis_config import AxisConfig
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, OverRangeError, check_timeout
from drivers.kinematics import Geometry, joints_to_angles
from drivers.motion import trapezoid_position, trapezoid_time_s
from drivers.roles import Reading

from .clock import VirtualClock
from .photocell import PhotocellModel, meter_reading_a, noisy_current_a, photocurrent_a
from .sample import Sample

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LampModel:
    """The simulated lamp: a point source of radiant intensity I [W/sr].

    I(t) = intensity_w_sr · (1 + drift_per_hour · t/3600) · (1 − warmup_deficit · e^(−t_on/warmup_tau_s)),
    t the hardware time, t_on the time since it was switched on.
    """

    intensity_w_sr: float = 1.0
    drift_per_hour: float = 0.0
    warmup_deficit: float = 0.0
    warmup_tau_s: float = 60.0

    def intensity(self, t_s: float, on_since_s: float) -> float:
        warm = 1.0 - self.warmup_deficit * np.exp(-(t_s - on_since_s) / self.warmup_tau_s)
        return self.intensity_w_sr * (1.0 + self.drift_per_hour * t_s / 3600.0) * warm


class World:
    """The simulated bench's physical state, shared by its simulated devices."""

    def __init__(self, kinematics: str, axes: Mapping[str, AxisConfig], geometry: Geometry, sample: Sample,
                 clock: VirtualClock | None = None, lamp: LampModel = LampModel(), settle_s: float = 0.0,
                 changer=None):
        self.kinematics = kinematics
        #: A sample changer (drivers.rig.ChangerConfig) or None: with its axis at the white
        #: position the optics see the white standard, else the sample.
        self.changer = changer
        self.axes = dict(axes)
        self.geometry = geometry
        self.sample = sample
        self.clock = clock if clock is not None else VirtualClock()
        self.lamp = lamp
        self.settle_s = settle_s
        self.joints = {name: cfg.park_deg for name, cfg in self.axes.items()}
        #: Simulated zero-offset errors: {joint: the joint angle [deg] at which its motor truly
        #: reads zero}. Default empty: the rig file's ``zero_offset_deg`` is right. ``joints``
        #: stays what the encoders report (the rig file's frame); the arm physically stands at
        #: joints − (zero_offset_deg − true zero offset), which only the optics see
        #: (:meth:`configuration_deg`). For rehearsing ``gonio calibrate zero``.
        self.true_zero_offset_deg: dict[str, float] = {}
        self.light_on = True
        self.light_on_since_s = self.clock.now()
        self.moves = 0  # changes of configuration, for the photocell's noise index

    @property
    def sample(self) -> Sample:
        """What the optics see: the sample, or the changer's white standard in its place."""
        c = self.changer
        if c is not None and abs(self.joints[c.axis] - c.white_deg) < abs(self.joints[c.axis] - c.sample_deg):
            return self.reference_sample(c.white_reflectance, self.moves)
        return self._sample

    @sample.setter
    def sample(self, sample: Sample) -> None:
        self._sample = sample

    def reference_sample(self, reflectance: float, ordinal: int = 0) -> Sample:
        """A white reference (a Lambertian of the given reflectance, e.g. Spectralon) to put
        in the sample's place; each reference measurement gets its own noise."""
        from processing.models import Lambert

        return Sample(Lambert(reflectance), self._sample.seed + 1_000_003 * (ordinal + 1), f"white reference {reflectance:g}")

    def mount(self, model, description: str) -> None:
        """Put a sample of the BRDF ``model`` on the holder, with the present sample's noise."""
        self._sample = Sample(model, self._sample.seed, description)

    def misalign_zeros(self, errors_deg: Mapping[str, float]) -> None:
        """Make the rig file's zero offsets wrong by ``errors_deg`` ({joint: deg}, see
        ``true_zero_offset_deg``): what ``gonio calibrate zero`` should find."""
        self.true_zero_offset_deg = {j: self.axes[j].zero_offset_deg - e for j, e in errors_deg.items()}

    @contextmanager
    def reference_in_place(self, reflectance: float, ordinal: int = 0):
        """The white reference (:meth:`reference_sample`) on the sample holder for the
        ``with`` block; the sample back afterwards, whatever happened."""
        saved = self._sample
        self._sample = self.reference_sample(reflectance, ordinal)
        try:
            yield
        finally:
            self._sample = saved

    def state(self) -> dict[str, float]:
        """What a journal row records of the world, for :meth:`resume`: when the lamp was
        switched on and how many moves were made (the photocell's noise index)."""
        return {"light_on_since_s": self.light_on_since_s, "moves": self.moves}

    def resume(self, joints: Mapping[str, float], t_s: float, state: Mapping[str, float]) -> None:
        """Continue from a recorded moment: the joints where they were (a changer's sample in
        the beam), the clock at ``t_s``, the lamp on since when :meth:`state` said."""
        self.joints.update(joints)
        if self.changer is not None:
            self.joints[self.changer.axis] = self.changer.sample_deg
        self.clock.advance(t_s - self.clock.now())
        self.light_on = True
        self.light_on_since_s = state.get("light_on_since_s", self.light_on_since_s)
        self.moves = state.get("moves", self.moves)

    def physical_joints_deg(self) -> dict[str, float]:
        """Where the joints physically stand [deg] (see ``true_zero_offset_deg``)."""
        true = self.true_zero_offset_deg
        return {n: v - (self.axes[n].zero_offset_deg - true[n]) if n in true else v for n, v in self.joints.items()}

    def configuration_deg(self) -> tuple[float, float, float, float]:
        """(φi, θi, φo, θo) [deg] of the arms' present (physical) positions."""
        return tuple(float(v) for v in joints_to_angles(self.kinematics, self.physical_joints_deg()))

    def irradiance_w_m2(self) -> float:
        """E⊥ at the sample, normal to the beam [W/m²]; 0 with the light off."""
        if not self.light_on:
            return 0.0
        return self.lamp.intensity(self.clock.now(), self.light_on_since_s) / self.geometry.light_distance_m**2


class SimulatedAxis:
    """One simulated joint; moves go through its group so that axes move together."""

    def __init__(self, group: "SimulatedAxisGroup", cfg: AxisConfig):
        self._group, self.cfg = group, cfg
        self.name, self.min_deg, self.max_deg = cfg.name, cfg.min_deg, cfg.max_deg
        self._setpoint: float | None = None

    def check(self, target_deg: float) -> None:
        if not (np.isfinite(target_deg) and self.min_deg <= target_deg <= self.max_deg):
            raise LimitError(f"axis {self.name}", "target", float(target_deg), self.min_deg, self.max_deg, "deg")

    def position_deg(self, timeout_s: float = 1.0) -> float:
        return float(self._group.world.joints[self.name])

    def setpoint_deg(self) -> float | None:
        return self._setpoint

    def move_to(self, target_deg: float, timeout_s: float) -> float:
        return self._group.move({self.name: target_deg}, timeout_s)[self.name]

    def stop(self, timeout_s: float = 1.0) -> None:
        """Moves are atomic in virtual time: there is never a move in progress to stop."""

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SimulatedAxisGroup:
    """All the simulated joints of a rig, moving simultaneously on trapezoidal profiles."""

    def __init__(self, world: World, name: str = "simulated"):
        self.world, self.name = world, name
        self.axes = {n: SimulatedAxis(self, cfg) for n, cfg in world.axes.items()}
        self.closed = False

    def check(self, targets_deg: Mapping[str, float]) -> None:
        for name, target in targets_deg.items():
            if name not in self.axes:
                raise DeviceError(f"axes {self.name}", f"no axis {name!r} (axes: {', '.join(self.axes)})")
            self.axes[name].check(target)

    def move_time_s(self, targets_deg: Mapping[str, float]) -> float:
        """The hardware time the move would take (slowest axis plus settle time)."""
        t = 0.0
        for name, target in targets_deg.items():
            cfg = self.world.axes[name]
            t = max(t, float(trapezoid_time_s(target - self.world.joints[name], cfg.max_velocity_deg_s, cfg.max_acceleration_deg_s2)))
        return t + self.world.settle_s

    def move(self, targets_deg: Mapping[str, float], timeout_s: float) -> dict[str, float]:
        if self.closed:
            raise DeviceError(f"axes {self.name}", "is closed")
        check_timeout(f"axes {self.name}", timeout_s)
        self.check(targets_deg)
        duration = self.move_time_s(targets_deg)
        start = dict(self.world.joints)
        if any(targets_deg[n] != start[n] for n in targets_deg):
            self.world.moves += 1
        elapsed = min(duration, timeout_s)
        self.world.clock.sleep(elapsed)
        for name, target in targets_deg.items():
            cfg = self.world.axes[name]
            self.axes[name]._setpoint = float(target)
            self.world.joints[name] = start[name] + float(trapezoid_position(
                elapsed, target - start[name], cfg.max_velocity_deg_s, cfg.max_acceleration_deg_s2))
        if duration > timeout_s:
            raise DeviceTimeoutError(f"axes {self.name}", f"move needs {duration:.3f} s, more than the timeout "
                                     f"{timeout_s:.3f} s; stopped at {self.positions_deg()}")
        return self.positions_deg()

    def positions_deg(self, timeout_s: float = 1.0) -> dict[str, float]:
        return {n: float(v) for n, v in self.world.joints.items()}

    def stop(self, timeout_s: float = 1.0) -> None:
        pass

    def park(self, timeout_s: float) -> dict[str, float]:
        return self.move({n: cfg.park_deg for n, cfg in self.world.axes.items()}, timeout_s)

    def close(self) -> None:
        if self.closed:
            return
        parked = {n: c.park_deg for n, c in self.world.axes.items() if c.on_close == "park"}
        if parked:
            try:
                self.move(parked, timeout_s=3600.0)
            except DeviceError as exc:  # close() must leave things safe, not raise
                log.warning("%s: parking on close failed: %s", self.name, exc)
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SimulatedPhotocell:
    """A photocell behind a picoammeter, reading the world (see :mod:`simulator.photocell`).

    Successive readings at one configuration differ (repeat index 0, 1, …); after the arms
    move away and back, or the light is switched, the sequence starts again, so a
    re-measured configuration reads the same values — whatever was measured before.
    """

    unit = "A"

    def __init__(self, world: World, cell: PhotocellModel = PhotocellModel(), name: str = "photocell"):
        self.world, self.cell, self.name = world, cell, name
        self.closed = False
        self._visit = (-1, None)
        self._index = 0

    def identify(self, timeout_s: float = 1.0) -> str:
        check_timeout(f"detector {self.name}", timeout_s)
        return f"simulated photocell ({self.world.sample.description})"

    def set_integration_s(self, seconds: float) -> None:
        """The integration time of the following readings [s]."""
        if not seconds > 0:
            raise LimitError(f"detector {self.name}", "integration time", seconds, 1e-6, 60.0, "s")
        self.cell = replace(self.cell, integration_s=float(seconds))

    def current_a(self) -> tuple[float, tuple[float, float, float, float]]:
        """The noisy photocurrent [A] now, before the meter's ranging; and the configuration."""
        config = self.world.configuration_deg()
        visit = (self.world.moves, config, self.world.light_on, self.world.sample.seed)
        if visit != self._visit:
            self._visit, self._index = visit, 0
        mean = photocurrent_a(self.world.sample.model, self.world.geometry, self.cell, *config, self.world.irradiance_w_m2())
        value = noisy_current_a(mean, self.cell, self.world.sample.seed, *config, index=self._index)
        self._index += 1
        return float(value), config

    def read(self, timeout_s: float = 1.0) -> Reading:
        check_timeout(f"detector {self.name}", timeout_s)
        if self.closed:
            raise DeviceError(f"detector {self.name}", "is closed")
        cell = self.cell
        duration = cell.integration_s + cell.readout_s
        if duration > timeout_s:
            raise DeviceTimeoutError(f"detector {self.name}", f"a reading takes {duration:g} s, more than the timeout {timeout_s:g} s")
        current, config = self.current_a()  # the irradiance at the start of the integration
        value, rng, over = meter_reading_a(current, cell.range_a)
        self.world.clock.sleep(duration)
        if bool(over):
            raise OverRangeError(f"detector {self.name}", f"reading over range (> {float(rng):g} A)")
        return Reading(float(value), "A", self.world.clock.now(),
                       {"range_a": float(rng), "integration_s": cell.integration_s, "configuration_deg": config,
                        "light_on": self.world.light_on})

    def close(self) -> None:
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SimulatedLight:
    """The simulated lamp's switch (or shutter). ``switchable=False`` mimics an always-on lamp."""

    def __init__(self, world: World, name: str = "lamp", switchable: bool = True):
        self.world, self.name, self.switchable = world, name, switchable

    def on(self, timeout_s: float = 1.0) -> None:
        check_timeout(f"light {self.name}", timeout_s)
        if not self.world.light_on:
            self.world.light_on = True
            self.world.light_on_since_s = self.world.clock.now()

    def off(self, timeout_s: float = 1.0) -> None:
        check_timeout(f"light {self.name}", timeout_s)
        if not self.switchable:
            raise DeviceError(f"light {self.name}", "is always on and cannot be switched off (no shutter): dark measurements are impossible")
        self.world.light_on = False

    def is_on(self, timeout_s: float = 1.0) -> bool:
        check_timeout(f"light {self.name}", timeout_s)
        return self.world.light_on

    def close(self) -> None:
        if self.switchable:
            self.world.light_on = False

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
