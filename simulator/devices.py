"""Simulated devices behind the driver roles, all looking at one shared :class:`World`.

The world holds what the physical bench would: the arms' joint positions, the lamp's state,
the sample (a BRDF) and the virtual clock. Axes move it (taking the hardware time their
trapezoidal profiles need), the light switches it, the photocell reads it. Nothing sleeps
unless the clock was given a realtime ``speed``.

Fly scans (:mod:`simulator.flyscan`): :meth:`SimulatedAxisGroup.start_move` returns at once
and leaves the world an ongoing :class:`~simulator.flyscan.Trajectory` started at the
clock's now; whatever reads the world afterwards (``joints``, :meth:`World.configuration_deg`,
positions, the photocell) sees the arms where the trajectory has them at ``clock.now()``.
:meth:`SimulatedPhotocell.read_buffered` integrates along it while it advances the clock,
and :meth:`SimulatedAxisGroup.stream_positions` reports it analytically without touching
the clock. A ``move``, ``stop`` or ``park`` ends the trajectory where the arms are.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from drivers.axis_config import AxisConfig
from drivers.clock import Clock
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, MoveAborted, OverRangeError, check_timeout
from drivers.kinematics import Geometry, joints_to_angles
from drivers.motion import move_time_s, trapezoid_position
from drivers.roles import Reading

from .clock import VirtualClock
from .flyscan import ROUND_TRIP_S, Trajectory, trajectory_readings
from .noise import configuration_hash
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
        # a VirtualClock; an emulated bench's world reads its emulators' clock through a view
        self.clock: Clock = clock if clock is not None else VirtualClock()
        self.lamp = lamp
        self.settle_s = settle_s
        self._trajectory: Trajectory | None = None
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
    def joints(self) -> dict[str, float]:
        """The joint positions [deg] the encoders report, at ``clock.now()``.

        While a trajectory (:meth:`SimulatedAxisGroup.start_move`) is under way the dict is
        brought up to date in place on every access, so every reader — the axes, the
        photocell's configuration, the camera's pose, a changer's position — sees the arms
        moving; once the trajectory has arrived it is dropped and the dict holds still.
        """
        tr = self._trajectory
        if tr is not None:
            now = self.clock.now()
            self._joints.update({k: float(v) for k, v in tr.positions_deg(now).items()})
            if now >= tr.t_end_s:
                self._trajectory = None
        return self._joints

    @joints.setter
    def joints(self, value: Mapping[str, float]) -> None:
        self._trajectory = None
        self._joints = dict(value)

    @property
    def trajectory(self) -> Trajectory | None:
        """The ongoing trajectory (None when the arms stand still)."""
        self.joints  # noqa: B018 (reading it drops an arrived trajectory)
        return self._trajectory

    def start_trajectory(self, trajectory: Trajectory | None) -> None:
        """Make ``trajectory`` the arms' motion from now (None: they stand where they are)."""
        self.end_trajectory()
        self._trajectory = trajectory

    def end_trajectory(self) -> None:
        """Stop the arms where the trajectory has them now (a no-op when still)."""
        tr = self._trajectory
        if tr is not None:
            now = self.clock.now()
            tr.stop(now)
            self._joints.update({k: float(v) for k, v in tr.positions_deg(now).items()})
            self._trajectory = None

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

        return Sample(Lambert(reflectance), self._sample.seed + 1_000_003 * (ordinal + 1),
                      f"white reference {reflectance:g}")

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
        self.end_trajectory()
        self.joints.update(joints)
        if self.changer is not None:
            self.joints[self.changer.axis] = self.changer.sample_deg
        assert isinstance(self.clock, VirtualClock)  # a resumed world is a simulated bench's, on its own clock
        self.clock.advance(t_s - self.clock.now())
        self.light_on = True
        self.light_on_since_s = state.get("light_on_since_s", self.light_on_since_s)
        self.moves = int(state.get("moves", self.moves))  # a count (the journal's JSON keeps it an int)

    def physical_joints_deg(self) -> dict[str, float]:
        """Where the joints physically stand [deg] (see ``true_zero_offset_deg``)."""
        true = self.true_zero_offset_deg
        return {n: v - (self.axes[n].zero_offset_deg - true[n]) if n in true else v for n, v in self.joints.items()}

    def configuration_deg(self) -> tuple[float, float, float, float]:
        """(φi, θi, φo, θo) [deg] of the arms' present (physical) positions."""
        phi_i, theta_i, phi_o, theta_o = (float(v)
                                          for v in joints_to_angles(self.kinematics, self.physical_joints_deg()))
        return phi_i, theta_i, phi_o, theta_o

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
        """A ``move`` is atomic in virtual time, so only a ``start_move`` can be under way; it
        is one trajectory of all its axes (a straight path), so stopping one stops them all
        (:meth:`SimulatedAxisGroup.stop`)."""
        self._group.stop(timeout_s)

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
        self.aborted = False  # abort(): no further move, no park on close (as on the servos)

    def check(self, targets_deg: Mapping[str, float]) -> None:
        for name, target in targets_deg.items():
            if name not in self.axes:
                raise DeviceError(f"axes {self.name}", f"no axis {name!r} (axes: {', '.join(self.axes)})")
            self.axes[name].check(target)

    def move_time_s(self, targets_deg: Mapping[str, float]) -> float:
        """The hardware time the move would take (slowest axis plus settle time): the drivers'
        and the planner's motion model (:func:`drivers.motion.move_time_s`)."""
        axes = self.world.axes
        return float(move_time_s(self.world.joints, targets_deg, {n: axes[n].max_velocity_deg_s for n in targets_deg},
                                 {n: axes[n].max_acceleration_deg_s2 for n in targets_deg}, self.world.settle_s))

    def move(self, targets_deg: Mapping[str, float], timeout_s: float) -> dict[str, float]:
        if self.closed:
            raise DeviceError(f"axes {self.name}", "is closed")
        if self.aborted:
            raise MoveAborted(f"axes {self.name}", "the axes were aborted: no move is made")
        check_timeout(f"axes {self.name}", timeout_s)
        self.check(targets_deg)
        self.world.end_trajectory()  # a streamed move under way: from where it has the arms now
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

    def _profile(self, value, names: list[str], what: str, maximum: str, unit: str) -> dict[str, float]:
        """Per axis of ``names``, the requested profile ``value`` (a float for all, a mapping
        per axis, None or an axis left out: the configured maximum), checked like
        :meth:`DynamixelBus._profile_units` (LimitError above the maximum or not > 0)."""
        if isinstance(value, Mapping):
            extra = set(value) - set(names)
            if extra:
                raise ValueError(f"{what} given for axes {sorted(extra)} that are not moved ({', '.join(names)})")
            given = {n: value.get(n) for n in names}
        else:
            given = {n: value for n in names}
        out = {}
        for n in names:
            top = float(getattr(self.world.axes[n], maximum))
            v = given[n]
            if v is None:
                out[n] = top
                continue
            v = float(v)
            if not 0.0 < v <= top:  # False for NaN too
                raise LimitError(f"axis {n}", what.removesuffix("_deg_s").removesuffix("_deg_s2"), v, 0.0, top, unit)
            out[n] = v
        return out

    def start_move(self, targets_deg: Mapping[str, float], velocity_deg_s: float | Mapping[str, float] | None = None,
                   acceleration_deg_s2: float | Mapping[str, float] | None = None):
        """Start a move of the named axes at a given profile and return at once (a fly scan's
        move; :meth:`drivers.dynamixel.bus.DynamixelBus.start_move`'s meaning).

        Everything is checked before anything changes: the targets against the soft limits,
        velocity and acceleration (a float for every axis, a mapping per axis; None or an
        axis left out: the configured maximum) against ``(0, maximum]``. Then the world holds
        the trajectory from the present positions, started at ``clock.now()``
        (:class:`simulator.flyscan.Trajectory`): when the moving axes' velocities and
        accelerations are proportional to their travel — what
        :meth:`drivers.fly.FlySegment.velocities_deg_s` and ``accelerations_deg_s2`` give —
        it is that :class:`~drivers.fly.FlySegment` (the lead axis's profile, the straight
        path); otherwise each axis runs its own trapezoid, as the servos would. Unlike the
        servos the simulation takes the profile exactly (no rounding down to register units).

        A start while a trajectory is under way starts the new one from where the arms are,
        at rest (the servos' re-planning with the velocity they have is not modelled). A
        move that changes a joint counts as a move of the world (``world.moves``, the
        stop-and-go photocell's visits), as :meth:`move` counts it.

        Returns
        -------
        drivers.dynamixel.bus.StartedMove
            ``t_start_s`` the clock now, ``predicted_s`` the trajectory's duration.
        """
        from drivers.dynamixel.bus import StartedMove

        if self.closed:
            raise DeviceError(f"axes {self.name}", "is closed")
        if self.aborted:
            raise MoveAborted(f"axes {self.name}", "the axes were aborted: no move is made")
        self.check(targets_deg)
        names = list(targets_deg)
        v = self._profile(velocity_deg_s, names, "velocity_deg_s", "max_velocity_deg_s", "deg/s")
        a = self._profile(acceleration_deg_s2, names, "acceleration_deg_s2", "max_acceleration_deg_s2", "deg/s^2")
        now = self.world.clock.now()
        if not names:
            return StartedMove({}, {}, {}, {}, now, 0.0)
        self.world.end_trajectory()
        start = {n: float(self.world.joints[n]) for n in names}
        targets = {n: float(targets_deg[n]) for n in names}
        trajectory = Trajectory(start, targets, v, a, now)
        for n in names:
            self.axes[n]._setpoint = targets[n]
        if any(targets[n] != start[n] for n in names):
            self.world.moves += 1
        self.world.start_trajectory(trajectory if trajectory.moving else None)
        if trajectory.segment is not None:  # the profile the segment runs (scaled to rounding)
            v.update(trajectory.segment.velocities_deg_s())
            a.update(trajectory.segment.accelerations_deg_s2())
        return StartedMove(targets_deg=targets, start_deg=start, velocity_deg_s=v, acceleration_deg_s2=a,
                           t_start_s=now, predicted_s=float(trajectory.duration_s))

    def stream_positions(self, axes=None, *, interval_s: float = 0.0, count: int | None = None,
                         until_s: float | None = None, timeout_s: float | None = None):
        """Positions along the ongoing trajectory, timestamped, from the analytic motion
        (:meth:`drivers.dynamixel.bus.DynamixelBus.stream_positions`'s meaning).

        Sample k is the Sync Read that starts at t0 + k·Δt, t0 the clock at this call and
        Δt = max(``interval_s``, :data:`simulator.flyscan.ROUND_TRIP_S`) (0 reads back to
        back, one round trip apart); its window is that round trip, ``t_s`` its middle, the
        positions those the trajectory has at ``t_s``. Without ``count`` and ``until_s`` the
        stream ends with the first sample that sees the axes arrived (one sample when they
        stand still); ``until_s``: no sample starts at or after it; ``timeout_s``: a
        DeviceTimeoutError after the first sample that starts past ``t0 + timeout_s`` with
        the axes still moving (default :data:`drivers.dynamixel.bus.STREAM_MARGIN_S` after
        the predicted arrival, which a simulated trajectory always meets).

        The clock is NOT advanced, and samples may lie in the clock's future. The clock is
        shared by every simulated device: on the bench the positions are streamed from
        another thread *while* the meter's buffered read blocks, both over the same seconds;
        in the simulation nothing runs concurrently, so a stream that advanced the clock
        would push the photocell's readings past the end of the move (or the readings would
        push the stream past it). The trajectory is known analytically, so the samples are
        exactly what the encoders would report at those instants whoever advances the clock.
        The trajectory is taken at this call: a ``stop`` made later is seen by samples after
        the stop that are yielded after it; samples already yielded show the motion as
        planned.
        """
        from drivers.dynamixel.bus import STREAM_MARGIN_S

        where = f"axes {self.name}"
        tr = self.world.trajectory
        if axes is None:
            names = list(tr.names) if tr is not None else list(self.axes)
        else:
            names = list(axes)
            for n in names:
                if n not in self.axes:
                    raise DeviceError(where, f"no axis {n!r} (axes: {', '.join(self.axes)})")
        if not names:
            raise ValueError(f"{where}: no axes to stream")
        if not (math.isfinite(interval_s) and interval_s >= 0):
            raise ValueError(f"{where}: interval_s {interval_s:g} must be >= 0")
        if count is not None and count < 1:
            raise ValueError(f"{where}: count {count} must be >= 1")
        if timeout_s is not None:
            check_timeout(where, timeout_s)
        if self.closed:
            raise DeviceError(where, "is closed")
        t0 = self.world.clock.now()
        still = {n: float(v) for n, v in self.world.joints.items()}
        t_end = tr.t_end_s if tr is not None else t0
        deadline = t0 + timeout_s if timeout_s is not None else max(t0, t_end) + STREAM_MARGIN_S
        dt = max(float(interval_s), ROUND_TRIP_S)
        return self._stream(tr, names, still, t0, dt, count, until_s, deadline, count is None and until_s is None)

    def _stream(self, tr, names, still, t0, dt, count, until_s, deadline, by_arrival):
        from drivers.dynamixel.bus import PositionSample

        k = 0
        while True:
            t_request = t0 + k * dt
            if until_s is not None and t_request >= until_s:
                return
            t_mid = t_request + 0.5 * ROUND_TRIP_S
            if tr is not None:
                at = tr.positions_deg(t_mid)
                positions = {n: float(at[n]) if n in at else still[n] for n in names}
                moving_now = t_mid < tr.t_end_s
            else:
                positions, moving_now = {n: still[n] for n in names}, False
            moving = {n: bool(moving_now and n in tr.moving) for n in names}
            yield PositionSample(t_mid, positions, moving, {n: (t_request, t_request + ROUND_TRIP_S) for n in names})
            k += 1
            if count is not None and k >= count:
                return
            if by_arrival:
                if not any(moving.values()):
                    return
                if t_request >= deadline:
                    raise DeviceTimeoutError(f"axes {self.name}", f"did not arrive by the end of the stream (clock "
                                             f"{deadline:.3f} s): at {positions}")

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the arms where they are: a streamed move under way ends at this instant
        (``move`` is atomic in virtual time and never in progress)."""
        tr = self.world.trajectory
        if tr is None:
            return
        self.world.end_trajectory()
        for n in tr.names:  # the goal is where the axis stopped, as on the servos
            self.axes[n]._setpoint = float(self.world.joints[n])

    def park(self, timeout_s: float) -> dict[str, float]:
        return self.move({n: cfg.park_deg for n, cfg in self.world.axes.items()}, timeout_s)

    def abort(self) -> None:
        """As :meth:`drivers.dynamixel.DynamixelBus.abort`: no move is made from then on,
        and closing parks nothing (:meth:`stop` ends a streamed move under way; a ``move`` is
        atomic in virtual time, so none is ever half-way). Only sets a flag."""
        self.aborted = True

    def close(self) -> None:
        if self.closed:
            return
        parked = {} if self.aborted else {n: c.park_deg for n, c in self.world.axes.items() if c.on_close == "park"}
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
        self._visit: tuple = (-1, None)  # (moves, configuration, light on, seed) of the last readings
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
        mean = photocurrent_a(self.world.sample.model, self.world.geometry, self.cell, *config,
                              self.world.irradiance_w_m2())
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
            raise DeviceTimeoutError(f"detector {self.name}",
                                     f"a reading takes {duration:g} s, more than the timeout {timeout_s:g} s")
        current, config = self.current_a()  # the irradiance at the start of the integration
        value, rng, over = meter_reading_a(current, cell.range_a)
        self.world.clock.sleep(duration)
        if bool(over):
            raise OverRangeError(f"detector {self.name}", f"reading over range (> {float(rng):g} A)")
        return Reading(float(value), "A", self.world.clock.now(),
                       {"range_a": float(rng), "integration_s": cell.integration_s, "configuration_deg": config,
                        "light_on": self.world.light_on})

    def read_buffered(self, count: int, interval_s: float, timeout_s: float | None = None):
        """``count`` readings ``interval_s`` apart, back to back on the meter's timer, while
        the arms may move (a fly scan; :meth:`drivers.keithley6485.Keithley6485.read_buffered`'s
        meaning).

        Reading k integrates over [t0 + k·Δt, t0 + k·Δt + T_int], t0 the clock at the call:
        its mean photocurrent is the time average along the world's trajectory, with the
        lamp's intensity at each instant, its noise that of a stop-and-go reading of that
        integration time and mean current (:mod:`simulator.flyscan`, the same function as
        the fast path :func:`simulator.flyscan.simulate_segments`), then the meter's ranging.
        The noise is keyed by the segment (its start and end configurations, the lead
        axis's velocity and acceleration, the buffer's start after the move's in µs, the
        reading index), so a re-run of the same segment
        reads the same numbers. With the arms still (no trajectory, or it arrived before t0)
        the readings are those of successive :meth:`read` calls at that configuration (the
        same noise keys and repeat indices; the lamp's intensity at each window's centre
        instead of its start). Windows after the arrival see the arms still at the end.

        The clock advances by count·Δt.

        Returns
        -------
        drivers.keithley6485.BufferedReadings
            ``values`` [A]; ``t_s = k·Δt`` (``t_s[0] == 0``); ``host_time_s`` = t0;
            ``interval_s``; ``meta`` with the ranges, the integration time and each window's
            configuration at its centre.

        Raises
        ------
        LimitError
            ``count`` outside 1 … 2500 or ``interval_s`` outside the arm timer's range.
        ValueError
            ``count`` not an integer, or ``interval_s`` shorter than the integration time.
        DeviceTimeoutError
            The run (count·Δt) is longer than ``timeout_s``; nothing was read.
        OverRangeError
            A reading over range (after the run, as on the meter; the clock has advanced).
        """
        from drivers.keithley6485 import ARM_TIMER_S, BUFFER_MAX, BufferedReadings

        where = f"detector {self.name}"
        if self.closed:
            raise DeviceError(where, "is closed")
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
            raise ValueError(f"{where}: buffered reading count {count!r} must be an integer 1 ... {BUFFER_MAX}")
        n = int(count)
        if not 1 <= n <= BUFFER_MAX:
            raise LimitError(where, "buffered reading count", n, 1, BUFFER_MAX)
        dt = float(interval_s)
        if not (math.isfinite(dt) and ARM_TIMER_S[0] <= dt <= ARM_TIMER_S[1]):
            raise LimitError(where, "buffered reading interval", dt, *ARM_TIMER_S, "s")
        cell = self.cell
        if dt < cell.integration_s * (1 - 1e-9):
            raise ValueError(f"{where}: buffered reading interval {dt:g} s is shorter than the integration time "
                             f"{cell.integration_s:g} s")
        if timeout_s is not None:
            check_timeout(where, timeout_s)
            if n * dt > timeout_s:
                raise DeviceTimeoutError(where, f"{n} readings {dt:g} s apart take {n * dt:g} s, more than the timeout "
                                         f"{timeout_s:g} s")
        world = self.world
        t0 = world.clock.now()
        tr = world.trajectory
        still_key = None
        if tr is None:  # successive read()s: the same visit and repeat indices
            config = world.configuration_deg()
            visit = (world.moves, config, world.light_on, world.sample.seed)
            if visit != self._visit:
                self._visit, self._index = visit, 0
            still_key = configuration_hash(world.sample.seed, *config, index=self._index + np.arange(n))
            self._index += n
        out = trajectory_readings(world, cell, tr, t0, n, dt, still_key)
        world.clock.sleep(n * dt)
        if np.any(out.over_range):
            k = int(np.flatnonzero(out.over_range)[0])
            raise OverRangeError(where, f"buffered reading {k + 1} of {n}: "
                                        f"reading over range (> {float(out.range_a[k]):g} A)")
        extra: dict[str, Any] = {}
        names = {f.name for f in dataclasses.fields(BufferedReadings)}
        if "t0_s" in names:  # t_s == 0 is the end of the first window (drivers.roles.BufferedReadings)
            extra = {"t0_s": t0 + cell.integration_s, "integration_s": cell.integration_s, "time_uncertainty_s": 0.0}
        centre = out.angles_deg[:, 1, :]
        return BufferedReadings(values=out.current_a, t_s=np.arange(n) * dt, unit="A",
                                status=np.zeros(n, dtype=np.int64), interval_s=dt, host_time_s=t0,
                                meta={"range_a": out.range_a, "integration_s": cell.integration_s,
                                      "configuration_deg": centre, "light_on": world.light_on,
                                      "moving": tr is not None}, **extra)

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
            raise DeviceError(f"light {self.name}",
                              "is always on and cannot be switched off (no shutter): dark measurements are impossible")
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
