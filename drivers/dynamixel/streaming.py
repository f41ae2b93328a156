"""Streamed moves for fly scans: a move started at a chosen profile, then its positions streamed back.

:class:`BusStreaming` is the layer of :class:`~drivers.dynamixel.bus.DynamixelBus` that
streams. :meth:`BusStreaming.start_move` sets the profile velocity (and acceleration) for the
move, sends the goals and returns at once (a :class:`StartedMove`);
:meth:`BusStreaming.stream_positions` then Sync Reads Moving..Present Position back to back
(or at a period) and yields timestamped :class:`PositionSample` until the axes arrive (or a
count, or a time on the bus clock). Waiting for arrival, a stream fails fast on a stalled
axis as a move does (:mod:`.motion`), and ends on an abort (:mod:`.core`). A later
:meth:`~.motion.BusMotion.move` restores the configured profile first.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Iterable, Iterator, Mapping

from ..errors import DeviceError, DeviceTimeoutError, ProtocolError, check_timeout
from .control_table import ACCELERATION_UNIT_RPM2, ERR_ALERT, VELOCITY_UNIT_RPM, decode_hardware_error
from .motion import STALL_S, BusMotion, ProfileMove, motion_block
from .servo import Servo
from .sync_read import sync_read
from .units import (
    acceleration_unit_deg_s2,
    joint_profile_units,
    path_deviation_deg,
    profile_time_s,
    requested_profile_units,
    velocity_unit_deg_s,
)

log = logging.getLogger(__name__)

#: Bus-clock seconds a stream waits for arrival beyond the predicted end of the streamed move
#: (when no ``timeout_s`` is given).
STREAM_MARGIN_S = 2.0


@dataclass(frozen=True)
class StartedMove:
    """What :meth:`DynamixelBus.start_move` sent: the move as the servos will run it.

    Attributes
    ----------
    targets_deg : dict of str to float
    start_deg : dict of str to float
        Positions read just before the goals were sent.
    velocity_deg_s, acceleration_deg_s2 : dict of str to float
        The profile velocity and acceleration of each axis at the joint, as the register
        units give them (rounded down from the request, never faster; capped by the servo's
        Velocity Limit).
    t_start_s : float
        Bus clock just before the goals' Sync Write.
    predicted_s : float
        The longest axis's profile time from ``start_deg``; the axes should arrive at about
        ``t_start_s + predicted_s``.
    path_deviation_deg : float
        With two or more axes moving: the worst distance [deg at the joint] of an axis from
        the straight joint-space line between ``start_deg`` and ``targets_deg``, at the same
        position of the axis that travels furthest, that the register units sent leave
        (:func:`~drivers.dynamixel.units.path_deviation_deg`); 0 for one axis.
    """

    targets_deg: dict[str, float]
    start_deg: dict[str, float]
    velocity_deg_s: dict[str, float]
    acceleration_deg_s2: dict[str, float]
    t_start_s: float
    predicted_s: float
    path_deviation_deg: float = 0.0


class PositionSample(tuple):
    """One sample of :meth:`DynamixelBus.stream_positions`: unpacks as ``(t_s, positions_deg)``.

    Attributes
    ----------
    t_s : float
        Bus clock at the middle of the Sync Read's round trip.
    positions_deg : dict of str to float
        Present positions, joint degrees, by axis.
    moving : dict of str to bool
        Each servo's Moving flag.
    windows_s : dict of str to (float, float)
        Per axis, the bus clock before the request and after the reply that gave its
        position: the instant the servo sampled lies within. The Sync Read's for most; the
        plain Read's for a servo whose Sync Read reply was lost and that was read alone.
    times_s : dict of str to float
        Per axis, the middle of its window (``t_s`` unless it was read alone).
    """

    moving: dict[str, bool]
    windows_s: dict[str, tuple[float, float]]
    times_s: dict[str, float]

    def __new__(cls, t_s: float, positions_deg: dict[str, float], moving: dict[str, bool],
                windows_s: dict[str, tuple[float, float]]) -> PositionSample:
        self = super().__new__(cls, (t_s, positions_deg))
        self.moving = moving
        self.windows_s = windows_s
        self.times_s = {name: 0.5 * (a + b) for name, (a, b) in windows_s.items()}
        return self

    @property
    def t_s(self) -> float:
        return self[0]

    @property
    def positions_deg(self) -> dict[str, float]:
        return self[1]


class BusStreaming(BusMotion):
    """Streamed moves of the axes of one bus, for fly scans (module notes)."""

    @staticmethod
    def _per_axis(value: float | Mapping[str, float] | None, names: list[str], what: str) -> dict[str, float | None]:
        if value is None or not isinstance(value, Mapping):
            return {n: value for n in names}
        extra = set(value) - set(names)
        if extra:
            raise ValueError(f"{what} given for axes {sorted(extra)} that are not moved ({', '.join(names)})")
        return {n: value.get(n) for n in names}

    def start_move(self, targets_deg: Mapping[str, float], velocity_deg_s: float | Mapping[str, float] | None = None,
                   acceleration_deg_s2: float | Mapping[str, float] | None = None) -> StartedMove:
        """Start a move of the named axes at a given profile velocity and return at once.

        Everything is checked before anything is sent: targets against the soft limits,
        velocity and acceleration against the configured maxima (and one register unit).
        Then one Sync Read of the start positions (clearing a fault latched while idle),
        one Sync Write of Profile Acceleration and Velocity, one of the goals, and one Sync
        Read of the three back (resent once to a servo that disagrees). It does not wait for
        arrival: follow the motion with :meth:`stream_positions`. The profile stays set until
        the next :meth:`move` (which restores the configured one) or ``start_move``.

        Parameters
        ----------
        targets_deg : mapping of str to float
            Joint targets, degrees, by axis name.
        velocity_deg_s : float or mapping of str to float, optional
            Profile velocity at the joint, for every axis or per axis; None (or an axis left
            out) is the configured ``max_velocity_deg_s``. Rounded down to register units.
        acceleration_deg_s2 : float or mapping of str to float, optional
            Likewise, the profile acceleration; None is the configured maximum.

            When both are given per axis for two or more axes that move (a straight path,
            :class:`~drivers.fly.FlySegment`'s ``velocities_deg_s()`` and
            ``accelerations_deg_s2()``), the register units are chosen together so that their
            ratios stay those requested (:func:`~drivers.dynamixel.units.joint_profile_units`:
            the lead axis never faster, possibly down to 75 % of its request; the others at
            the nearest units to its ratio): rounding each down alone would bend the path.
            :attr:`StartedMove.path_deviation_deg` reports what the units leave. An axis given
            both then may ask for less than one register unit (a joint with a small share of
            the path): it takes one unit, and the deviation says what that costs.

        Returns
        -------
        StartedMove

        Raises
        ------
        LimitError
            A target, velocity or acceleration outside its limits; nothing was sent.
        DeviceError
            An unknown axis (nothing sent), or a servo that answers no read (names it).
        ProtocolError
            A servo did not take its profile or goal after two Sync Writes.
        MoveAborted
            :meth:`abort` was called: nothing is sent.
        """
        self.check(targets_deg)
        names = list(targets_deg)
        velocities = self._per_axis(velocity_deg_s, names, "velocity_deg_s")
        accelerations = self._per_axis(acceleration_deg_s2, names, "acceleration_deg_s2")
        servos = [self._servos[n] for n in names]
        path = isinstance(velocity_deg_s, Mapping) and isinstance(acceleration_deg_s2, Mapping)
        # The axes given both a velocity and an acceleration: on a path, their units are chosen together.
        both = {n: (v, a) for n in names if (v := velocities[n]) is not None and (a := accelerations[n]) is not None}
        profile = {s.name: requested_profile_units(s.cfg, velocities[s.name], accelerations[s.name],
                                                   (s.velocity_units, s.acceleration_units),
                                                   below_unit=path and s.name in both) for s in servos}
        if not names:
            return StartedMove({}, {}, {}, {}, self.clock.now(), 0.0)
        self._ensure_open()
        self._refuse_if_aborted()
        move = ProfileMove({k: float(v) for k, v in targets_deg.items()})
        with self._link.lock:
            state = self._poll(servos, move)
            start = {n: state[n][1] for n in names}
            distances = {s.name: s.distance_ticks(move.targets[s.name]) for s in servos}
            travel = {n: move.targets[n] - start[n] for n in names}
            together = [s for s in servos if distances[s.name] != 0 and s.name in both]
            if len(together) >= 2 and path:
                requested = {s.name: (float(both[s.name][0]) / velocity_unit_deg_s(s.cfg),
                                      float(both[s.name][1]) / acceleration_unit_deg_s2(s.cfg)) for s in together}
                maxima = {s.name: (min(s.velocity_units, s.effective_velocity_units), s.acceleration_units)
                          for s in together}
                lead = max(requested, key=lambda k: requested[k][0])
                units, _ = joint_profile_units(requested, maxima, {k: distances[k] for k in requested},
                                               {k: travel[k] for k in requested}, lead)
                profile.update(units)
            for s in servos:
                v_units = min(profile[s.name][0], s.effective_velocity_units)
                if v_units < profile[s.name][0]:
                    log.warning("axis %s: Profile Velocity %d is above the servo's Velocity Limit; it will move at %d",
                                s.name, profile[s.name][0], v_units)
                profile[s.name] = (v_units, profile[s.name][1])
            t_start = self.clock.now()
            self._send_profiles(servos, {n: (p[1], p[0]) for n, p in profile.items()})
            self._send_goals(servos, move.targets)
            move.goals_sent = True
            self._confirm_profiles_and_goals(servos, profile, move.targets)
            predicted = {s.name: profile_time_s(distances[s.name], *profile[s.name]) for s in servos}
            for n in names:
                self._started[n] = t_start + predicted[n]
        moving = [n for n in names if distances[n] != 0]
        deviation = 0.0
        if len(moving) >= 2:
            lead = max(moving, key=lambda n: abs(distances[n]))
            deviation = path_deviation_deg({n: distances[n] for n in moving}, {n: travel[n] for n in moving},
                                           {n: profile[n] for n in moving}, lead)
        gears = {s.name: abs(s.cfg.gear_ratio) for s in servos}
        return StartedMove(
            targets_deg=dict(move.targets), start_deg=start,
            velocity_deg_s={n: profile[n][0] * VELOCITY_UNIT_RPM * 6.0 / gears[n] for n in names},
            acceleration_deg_s2={n: profile[n][1] * ACCELERATION_UNIT_RPM2 / 10.0 / gears[n] for n in names},
            t_start_s=t_start, predicted_s=max(predicted.values()), path_deviation_deg=deviation)

    def _confirm_profiles_and_goals(self, servos: list[Servo], profile: Mapping[str, tuple[int, int]],
                                    targets_deg: Mapping[str, float]) -> None:
        """Read Profile Acceleration..Goal Position back (one Sync Read of 12 bytes); resends
        profile and goal once to a servo that disagrees (one with the alert bit ignores goals
        and is left to the stream)."""
        first, last = servos[0].table["Profile Acceleration"], servos[0].table["Goal Position"]
        length = last.address + last.size - first.address
        for attempt in range(2):
            replies = sync_read(self._link, self.clock, first.address, length, servos)
            wrong = []
            for s in servos:
                data, err = replies[s.id]
                got = s.table.decode(first.address, data)
                want = (profile[s.name][1], profile[s.name][0], s.goal_raw(targets_deg[s.name]))
                if (got["Profile Acceleration"], got["Profile Velocity"], got["Goal Position"]) != want \
                        and not err & ERR_ALERT:
                    wrong.append(s)
            if not wrong:
                return
            if attempt == 0:
                log.warning("%s: profile or goal position not taken; sending them again", self._names(wrong))
                self._send_profiles(wrong, {s.name: (profile[s.name][1], profile[s.name][0]) for s in wrong})
                self._send_goals(wrong, targets_deg)
        raise ProtocolError(self._names(wrong), f"the servos did not take their profiles and goal positions "
                            f"{[targets_deg[s.name] for s in wrong]} deg after two sync writes on {self.port}")

    def stream_positions(self, axes: Iterable[str] | None = None, *, interval_s: float = 0.0,
                         count: int | None = None, until_s: float | None = None,
                         timeout_s: float | None = None) -> Iterator[PositionSample]:
        """Sync Read the present positions of ``axes`` over and over; yield timestamped samples.

        Each sample is one Sync Read of Moving..Present Position (122..135) for all the axes;
        a servo whose reply is lost or garbled is read alone (as for every Sync Read of the
        bus), and one that answers neither way ends the stream with a DeviceError naming it.
        Time is the bus clock: ``t_s`` is the middle of the round trip (see
        :class:`PositionSample` for each axis's window). The link lock is held for one sample
        at a time, never between samples; leaving the loop early does not stop the axes
        (:meth:`stop` does).

        Parameters
        ----------
        axes : iterable of str, optional
            Axis names; by default those of the :meth:`start_move` calls not yet streamed to
            arrival, else every axis.
        interval_s : float
            Bus-clock period between the starts of two samples; 0 reads back to back.
        count : int, optional
            Stop after this many samples.
        until_s : float, optional
            Stop once the bus clock reaches this time (no sample starts at or after it).
        timeout_s : float, optional
            Without ``count`` and ``until_s`` the stream ends with the sample that sees every
            axis arrived (stopped, within ``tolerance_deg`` of its last goal); it raises
            DeviceTimeoutError if that has not happened ``timeout_s`` after the stream began
            (by default, :data:`STREAM_MARGIN_S` after the predicted end of the streamed move).

        Raises
        ------
        DeviceError
            An unknown axis (at the call, before anything is sent), or a servo that answers
            neither the Sync Read nor reads alone.
        HardwareFault
            A servo latched a hardware error during the stream (no reboot mid-stream: the
            caller stops and decides).
        DeviceTimeoutError
            The axes did not arrive in time (names axes, goals and positions).
        TorqueOff, MotionStalled
            Waiting for arrival, an axis stood still short of its goal for :data:`STALL_S`
            (as in :meth:`move`): it was stopped.
        MoveAborted
            :meth:`abort` was called during the stream: every axis was stopped where it was.
        """
        if axes is None:
            names = [n for n in self._started if n in self._servos] or list(self._servos)
        else:
            names = list(axes)
            for n in names:
                if n not in self._servos:
                    raise DeviceError(self.device, f"unknown axis {n!r}; this bus has {', '.join(self._servos)}")
        if not names:
            raise ValueError(f"{self.device}: no axes to stream")
        if interval_s < 0 or not math.isfinite(interval_s):
            raise ValueError(f"{self.device}: interval_s {interval_s:g} must be >= 0")
        if count is not None and count < 1:
            raise ValueError(f"{self.device}: count {count} must be >= 1")
        if timeout_s is not None:
            check_timeout(self.device, timeout_s)
        self._ensure_open()
        return self._stream(names, interval_s, count, until_s, timeout_s)

    def _stream(self, names: list[str], interval_s: float, count: int | None, until_s: float | None,
                timeout_s: float | None) -> Iterator[PositionSample]:
        servos = [self._servos[n] for n in names]
        address, length = motion_block(servos)
        by_arrival = count is None and until_s is None
        now = self.clock.now()
        if timeout_s is not None:
            deadline = now + timeout_s
        else:
            deadline = max([now] + [self._started.get(n, now) for n in names]) + STREAM_MARGIN_S
        taken = 0
        still: dict[str, tuple[float, float]] = {}  # axis -> (where it stood, since when): stall detection
        while True:
            t_request = self.clock.now()
            if until_s is not None and t_request >= until_s:
                return
            self._ensure_open()
            windows: dict[int, tuple[float, float]] = {}
            with self._link.lock:
                replies = sync_read(self._link, self.clock, address, length, servos, windows=windows)
                positions, moving = {}, {}
                for s in servos:
                    data, err = replies[s.id]
                    values = s.table.decode(address, data)
                    positions[s.name] = s.observe(values["Present Position"])
                    moving[s.name] = bool(values["Moving"])
                    if err & ERR_ALERT:
                        self._stream_alert(s)
            sample_windows = {s.name: windows[s.id] for s in servos}
            # The Sync Read's window is the earliest (every id it answered shares it).
            t_mid = 0.5 * sum(min(sample_windows.values()))
            yield PositionSample(t_mid, positions, moving, sample_windows)
            taken += 1
            if count is not None and taken >= count:
                return
            if by_arrival:
                goals = {s.name: self._halted.get(s.name, s.setpoint_deg) for s in servos}
                known = {n: g for n, g in goals.items() if g is not None}  # an axis never sent a goal has none
                pending = [s for s in servos if moving[s.name] or (
                    s.name in known and abs(positions[s.name] - known[s.name]) > s.cfg.tolerance_deg)]
                if not pending:
                    for s in servos:
                        self._started.pop(s.name, None)
                    return
                now = self.clock.now()
                for s in pending:  # standing still short of the goal: a stall, as in move()
                    ref = still.get(s.name)
                    if moving[s.name] or ref is None or abs(positions[s.name] - ref[0]) > s.cfg.tolerance_deg:
                        still[s.name] = (positions[s.name], now)
                stalled = [s for s in pending if now - still[s.name][1] >= STALL_S]
                if stalled:  # not moving, so pending for being short of a known goal
                    raise self._stalled(stalled, known, positions)
                if self.clock.now() >= deadline:
                    detail = "; ".join(f"{s.name}: goal {goals[s.name]} deg, at {positions[s.name]:.3f} deg"
                                       f"{' (moving)' if moving[s.name] else ''}" for s in pending)
                    raise DeviceTimeoutError(self._names(pending), f"did not arrive by the end of the stream "
                                             f"(bus clock {deadline:.3f} s): {detail}")
            if interval_s:
                wait = t_request + interval_s - self.clock.now()
                if until_s is not None:
                    wait = min(wait, until_s - self.clock.now())
                self._sleep(wait)

    def _stream_alert(self, servo: Servo) -> None:
        """A servo set the alert bit mid-stream: log a warning, raise HardwareFault if latched."""
        regs = servo.read(self._link, "Torque Enable", "Hardware Error Status")
        hw_error = regs["Hardware Error Status"]
        if hw_error and (not regs["Torque Enable"] or hw_error & servo.shutdown_mask):
            raise servo.fault(self._link, hw_error, "during a position stream; stop the axes and move again "
                              "(move() reboots and reconfigures the servo)")
        if hw_error:
            log.warning("axis %s: hardware warning %s during a stream, torque still on", servo.name,
                        ", ".join(decode_hardware_error(hw_error)))
