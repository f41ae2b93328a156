"""A bus of Dynamixel X-series servos that move together (the :class:`~drivers.roles.AxisGroup` role).

One :class:`DynamixelBus` owns one serial port. A move is a Sync Read of the start positions
(for the prediction, and to clear a fault latched while idle), one Sync Write of every goal
position, a Sync Read of the goals back (a Sync Write has no status, so a servo that missed
it would otherwise only show up as a timeout), then sleeps on the injected clock through the
predicted trapezoidal profile time with a Sync Read of Moving and Present Position every
:data:`WATCH_INTERVAL_S` (the SDK busy-waits on every reply, so polling a moving servo in a
tight loop would burn a core), then such Sync Reads at ``poll_interval_s`` until every axis
is within its tolerance and stopped, or the timeout passes.

A move that cannot arrive fails fast (a stream waiting for arrival too): an axis short of
its target that stands still (not Moving, within its tolerance of where it stood) for
:data:`STALL_S` is stopped and its Torque
Enable and Hardware Error Status read; the move raises
:class:`~drivers.errors.TorqueOff` (torque switched off, e.g. by another program: waiting or
retrying cannot help) or :class:`~drivers.errors.MotionStalled` naming the axis, its target,
its position and what was read, instead of waiting out the timeout. A later move of an axis
found with its torque off reads Torque Enable first and, still off, is refused at once.

:meth:`DynamixelBus.abort` (a second Ctrl-C) only sets a flag: every wait of a move or a
stream is sliced to :data:`ABORT_POLL_S` of the bus clock, and the first slice that finds the
flag stops every axis where it is (goal := present position) and raises
:class:`~drivers.errors.MoveAborted`; no goal is sent after it, and closing does not park.

Every transaction with a reply, opening included, is retried by the one policy of
:mod:`.retry`. A Sync Read (start positions, goals read back, arrival polls, positions, stop)
is sent once, as each servo's first attempt: a servo whose reply is missing or garbled is
then asked alone, with plain Reads, for the policy's remaining attempts. One bad reply among
four servos so costs one plain Read, not the whole Sync Read again, and a noisy bus that
spoils some reply of most Sync Reads still moves. Only a servo that answers neither way
fails the move, and the error names it; :meth:`DynamixelBus.stop` still stops the servos
that do answer.

A servo whose status carries the hardware alert is examined; a latched error (overload,
overheating, ...) is cleared by a reboot, the servo is reconfigured and the move retried
once for it; a second fault raises :class:`~drivers.errors.HardwareFault`.

A streamed move (for fly scans) is :meth:`DynamixelBus.start_move`, which sets the profile
velocity (and acceleration) for the move, sends the goals and returns at once, then
:meth:`DynamixelBus.stream_positions`, which Sync Reads Moving..Present Position back to back
(or at a period) and yields timestamped samples until the axes arrive (or a count, or a time
on the bus clock). A later :meth:`DynamixelBus.move` restores the configured profile first.

Protocol facts: ROBOTIS e-manual, Protocol 2.0 and the X-series control tables; the SDK's
behaviour: docs/hardware.md.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Mapping

from ..axis_config import AxisConfig, AxisConfigError
from ..clock import SYSTEM_CLOCK, Clock
from ..errors import (
    ClosesSafely,
    DeviceError,
    DeviceTimeoutError,
    LimitError,
    MotionStalled,
    MoveAborted,
    NotConnectedError,
    ProtocolError,
    TorqueOff,
    check_timeout,
)
from .axis import DynamixelAxis
from .control_table import ACCELERATION_UNIT_RPM2, ERR_ALERT, PROFILE_MAX_UNITS, VELOCITY_UNIT_RPM, decode_hardware_error
from .link import SdkLink, StatusRefused
from .servo import Recovery, Servo
from .status import ServoStatus, read_status
from .units import joint_profile_units, path_deviation_deg, profile_time_s

log = logging.getLogger(__name__)

_MOTION_FIRST, _MOTION_LAST = "Moving", "Present Position"  # 122..135, one block per poll
_CLOSE_MARGIN_S = 2.0  # time allowed beyond the predicted profile when parking on close
#: Bus-clock seconds between the progress polls of a move while its profile runs: an axis that
#: does not move is seen then, not only after the profile (one Sync Read a second costs nothing).
WATCH_INTERVAL_S = 1.0
#: Bus-clock seconds an axis short of its target may stand still (not Moving, within its
#: tolerance of where it stood) before the move fails (TorqueOff / MotionStalled) rather than
#: waiting for its timeout. A joint slower than tolerance_deg per STALL_S would be taken for stalled.
STALL_S = 2.0
#: The longest slice of any wait of a move or stream on the bus clock: abort() is acted on within it.
ABORT_POLL_S = 0.05
#: Bus-clock seconds a stream waits for arrival beyond the predicted end of the streamed move
#: (when no ``timeout_s`` is given).
STREAM_MARGIN_S = 2.0
_FLOOR_EPS = 1e-9  # as in .units: a request that is an exact multiple of a unit keeps it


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

    def __new__(cls, t_s: float, positions_deg: dict[str, float], moving: dict[str, bool],
                windows_s: dict[str, tuple[float, float]]):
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


@dataclass
class _Move:
    """Book-keeping of one move: targets, which axes were rebooted, warnings already logged."""

    targets: dict[str, float]
    recovered: set[str] = field(default_factory=set)
    warned: dict[str, int] = field(default_factory=dict)
    goals_sent: bool = False


class DynamixelBus(ClosesSafely):
    """Dynamixel servos on one serial port, moving together.

    Opens the port and configures every servo on construction (ping and model check,
    Status Return Level 2, torque off, Extended Position mode, profile velocity and
    acceleration from the config, goal := present, torque on).

    Parameters
    ----------
    port : str
        Serial device, e.g. ``"/dev/ttyUSB0"`` (or a pty of the emulator).
    baudrate : int
        Bits per second, as set in the servos' Baud Rate (8): 57600 from the factory.
    axes : iterable of AxisConfig
        The axes on this bus; names and ids must be unique and all share one ``bus`` name.
    clock : Clock
        Time for profile waits, polls and timeouts (a shared VirtualClock in simulations).
    retries : int, optional
        Extra attempts after a missing or corrupt reply, for every transaction (opening
        included); by default the policy's (:data:`.retry.ATTEMPTS` attempts in all).
    poll_interval_s : float
        Seconds between arrival polls once the predicted profile time has passed.
    reply_allowance_s : float, optional
        Extra real seconds for every reply window and retry settle
        (:class:`~drivers.dynamixel.link.SdkLink`); by default the link's own choice, which
        allows for the scheduler over a pseudo-terminal and nothing on a wire.
    configure : bool
        False opens (and holds) the port only, sending nothing: the servos are left as they
        are until :meth:`configure`, and :meth:`release` lets go of the port without touching
        them (a bench whose other devices failed to open changes nothing here).

    Raises
    ------
    AxisConfigError
        A config the servo cannot honour (unknown model, limits beyond ±256 turns,
        a velocity below one register unit), or duplicate names or ids; nothing is sent.
    NotConnectedError
        The port cannot be opened, a servo does not answer, or its model differs.
    HardwareFault
        A servo's latched hardware error survives a reboot.
    """

    def __init__(self, port: str, baudrate: int, axes: Iterable[AxisConfig], clock: Clock = SYSTEM_CLOCK,
                 retries: int | None = None, *, poll_interval_s: float = 0.02, reply_allowance_s: float | None = None,
                 configure: bool = True):
        configs = list(axes)
        if not configs:
            raise ValueError(f"dynamixel bus {port}: no axes given")
        if poll_interval_s <= 0:
            raise ValueError(f"dynamixel bus {port}: poll_interval_s {poll_interval_s:g} must be > 0")
        self._check_unique(port, configs)
        self._servos = {cfg.name: Servo(cfg) for cfg in configs}
        self.port = port
        self.device = f"dynamixel bus {port}"
        self.baudrate = baudrate
        self.clock = clock
        self.poll_interval_s = float(poll_interval_s)
        self.recoveries: list[Recovery] = []
        self._closed = False
        self._configured = False  # every servo configured by configure(): close() then makes them safe
        self._profiled: set[str] = set()  # axes whose profile registers differ from their config
        self._started: dict[str, float] = {}  # axis -> bus clock when its streamed move should end
        self._halted: dict[str, float] = {}  # axis -> where stop() told it to hold, until its next goal
        self._aborted = threading.Event()  # abort(): no further goal, every wait ends
        self._torque_off: set[str] = set()  # axes a move found with the torque off: read again before a goal
        self._link = SdkLink(port, baudrate, retries=retries, names={s.id: s.name for s in self._servos.values()},
                             reply_allowance_s=reply_allowance_s)
        self.axes: dict[str, DynamixelAxis] = {name: DynamixelAxis(self, s) for name, s in self._servos.items()}
        self._link.open()
        if configure:
            self.configure()

    def configure(self) -> None:
        """Ping every servo and check its model (nothing changes yet), then configure each
        (class notes). On a failure the port is closed, the servos left as they are then."""
        try:
            with self._link.lock:
                for servo in self._servos.values():
                    self._find_servo(servo)
                for servo in self._servos.values():
                    self._open_servo(servo)
        except BaseException:
            self.release()
            raise
        self._configured = True

    @staticmethod
    def _check_unique(port: str, configs: list[AxisConfig]) -> None:
        names, ids = set(), {}
        for cfg in configs:
            if cfg.bus != configs[0].bus:
                raise AxisConfigError(cfg.name, "bus", f"{cfg.bus!r} differs from {configs[0].bus!r} of axis "
                                      f"{configs[0].name!r} on the same port {port}")
            if cfg.name in names:
                raise AxisConfigError(cfg.name, "name", f"{cfg.name!r} is used twice on {port}")
            if cfg.id in ids:
                raise AxisConfigError(cfg.name, "id", f"{cfg.id} is already used by axis {ids[cfg.id]!r} on {port}")
            names.add(cfg.name)
            ids[cfg.id] = cfg.name

    def _find_servo(self, servo: Servo) -> None:
        try:
            model_number, _ = self._link.ping(servo.id)
        except DeviceTimeoutError as exc:
            raise NotConnectedError(f"axis {servo.name}", f"no Dynamixel answers at id {servo.id} on {self.port} at "
                                    f"{self.baudrate} baud ({exc}); check power, wiring, id and baud rate") from exc
        servo.check_model(self._link, model_number)

    def _open_servo(self, servo: Servo) -> None:
        hw_error = servo.configure(self._link)
        if hw_error:  # latched before we came: clear it now rather than on the first move
            self.recoveries.append(servo.recover(self._link, self.clock, hw_error))
        else:
            servo.unwrap_at_open(servo.last_raw)
        deg = servo.observe(servo.last_raw)
        log.info("axis %s: %s id %d on %s ready at %.3f deg (firmware %s)", servo.name, servo.table.name,
                 servo.id, self.port, deg, servo.firmware)

    # -- AxisGroup -----------------------------------------------------------------------------
    def check(self, targets_deg: Mapping[str, float]) -> None:
        """Raise for an unknown axis or a target outside its limits; never sends anything."""
        for name, target in targets_deg.items():
            servo = self._servos.get(name)
            if servo is None:
                raise DeviceError(self.device,
                                  f"unknown axis {name!r}; this bus has {', '.join(self._servos)}")
            cfg = servo.cfg
            if not cfg.min_deg <= target <= cfg.max_deg:  # False for NaN too
                raise LimitError(f"axis {name}", "target", target, cfg.min_deg, cfg.max_deg, "deg")

    def move(self, targets_deg: Mapping[str, float], timeout_s: float) -> dict[str, float]:
        """Move the named axes simultaneously and wait for arrival.

        Parameters
        ----------
        targets_deg : mapping of str to float
            Joint targets, degrees, by axis name.
        timeout_s : float
            Bound on the whole move (clock time), including recoveries.

        Returns
        -------
        dict of str to float
            Read-back joint positions, degrees, from the poll that saw every axis arrive
            (stopped and within ``tolerance_deg``).

        Raises
        ------
        LimitError
            A target outside its axis's limits; nothing was sent.
        DeviceTimeoutError
            The predicted profile alone exceeds ``timeout_s`` (nothing sent), or the axes did
            not arrive in time (names axes, targets and positions).
        HardwareFault
            An axis faulted again after its reboot and retry.
        TorqueOff, MotionStalled
            An axis stood still short of its target for :data:`STALL_S` (module notes): it was
            stopped; the error names it, its target, its position and its Torque Enable.
        MoveAborted
            :meth:`abort` was called: before the goals (nothing sent) or during the wait (every
            axis stopped where it was).
        """
        check_timeout(self.device, timeout_s)
        self.check(targets_deg)
        if not targets_deg:
            return {}
        self._ensure_open()
        self._refuse_if_aborted()
        servos = [self._servos[name] for name in targets_deg]
        move = _Move({k: float(v) for k, v in targets_deg.items()})
        with self._link.lock:
            deadline = self.clock.now() + timeout_s
            self._restore_profiles(servos)
            start = self._poll(servos, move)  # fresh positions for the prediction; clears stale faults
            predicted = max(self._predict(s, move.targets[s.name]) for s in servos)
            if predicted > timeout_s:
                raise DeviceTimeoutError(self._names(servos), f"the move needs {predicted:.3g} s by its profile, "
                                         f"more than the timeout {timeout_s:g} s; no goal was sent")
            self._refuse_torque_off(servos)
            self._refuse_if_aborted()
            self._send_goals(servos, move.targets)
            move.goals_sent = True
            sent = self.clock.now()
            self._confirm_goals(servos, move.targets)
            # The goals read back: the servos have started by now, so the profile ends no sooner.
            profile_end = self.clock.now() + predicted
            still = {s.name: (start[s.name][1], sent) for s in servos}
            return self._wait_arrival(servos, move, deadline, timeout_s, profile_end, still)

    def _predict(self, servo: Servo, target_deg: float) -> float:
        """Profile time, seconds, from the last reading to ``target_deg``."""
        distance = servo.goal_raw(target_deg) + servo.turn_offset_ticks - servo.last_ticks
        return profile_time_s(distance, servo.effective_velocity_units, servo.acceleration_units)

    def _send_goals(self, servos: list[Servo], targets_deg: Mapping[str, float]) -> None:
        item = servos[0].table["Goal Position"]
        self._link.sync_write(item.address, item.size,
                              {s.id: item.to_bytes(s.goal_raw(targets_deg[s.name])) for s in servos})
        for s in servos:
            s.setpoint_deg = float(targets_deg[s.name])
            self._halted.pop(s.name, None)

    def _read_each(self, address: int, length: int, servos: list[Servo], timeout_s: float = 1.0,
                   windows: dict[int, tuple[float, float]] | None = None,
                   ) -> tuple[dict[int, tuple[bytes, int]], list[tuple[Servo, DeviceError]]]:
        """One Sync Read, then plain Reads of the servos whose reply was missing or garbled:
        ``({id: (bytes, ERR byte)}, [(servo, error) for those that answered neither way])``.

        Each such servo gets the retry policy's remaining attempts as plain Reads
        (:meth:`~.link.SdkLink.read_alone`; a refusal ends them). Nothing is raised for a servo (I/O errors of the port aside), so that the caller
        knows every servo that answered. ``windows``, when given, receives per id that
        answered the bus clock before the request and after the reply that answered it.
        """
        t0 = self.clock.now()
        replies, missing = self._link.sync_read_answers(address, length, [s.id for s in servos])
        if windows is not None:
            t1 = self.clock.now()
            windows.update({i: (t0, t1) for i in replies})
        failed: list[tuple[Servo, DeviceError]] = []
        for s in servos:
            if s.id not in missing:
                continue
            try:
                t0 = self.clock.now()
                replies[s.id] = self._link.read_alone(s.id, address, length, timeout_s)
                if windows is not None:
                    windows[s.id] = (t0, self.clock.now())
            except (DeviceTimeoutError, ProtocolError) as exc:
                failed.append((s, exc))
        return replies, failed

    def _unanswered(self, address: int, length: int, servos: list[Servo],
                    failed: list[tuple[Servo, DeviceError]]) -> DeviceError:
        """The error for servos that answered neither a Sync Read nor plain Reads; names them."""
        link = self._link
        what = f"sync read {length} byte(s) at {address} from ids {[s.id for s in servos]}: no valid reply, nor alone:"
        details = [(s, str(exc)[len(exc.device) + 2:]) for s, exc in failed]
        if len(failed) == 1:
            (s, detail), = details
            device = link.device(s.id)
            message = f"{what} {detail}"
        else:
            device = (f"axes {', '.join(s.name for s, _ in failed)} (ids {', '.join(str(s.id) for s, _ in failed)} "
                      f"on {self.port})")
            message = f"{what} " + "; ".join(f"{s.name}: {detail}" for s, detail in details)
        kind = type(failed[0][1])
        return (ProtocolError if kind is StatusRefused else kind)(device, message)

    def _sync_read(self, address: int, length: int, servos: list[Servo], timeout_s: float = 1.0,
                   windows: dict[int, tuple[float, float]] | None = None) -> dict[int, tuple[bytes, int]]:
        """:meth:`_read_each`, raising for the servos that answered neither way."""
        replies, failed = self._read_each(address, length, servos, timeout_s, windows)
        if failed:
            raise self._unanswered(address, length, servos, failed)
        return replies

    def _confirm_goals(self, servos: list[Servo], targets_deg: Mapping[str, float]) -> None:
        """Read the goals back (one Sync Read): a Sync Write has no status, so a servo that
        missed it would otherwise only show up as a timeout. Resends once to the servos that
        disagree; a servo with the alert bit is left to the arrival poll (it ignores goals)."""
        item = servos[0].table["Goal Position"]
        for attempt in range(2):
            replies = self._sync_read(item.address, item.size, servos)
            wrong = [s for s in servos if not replies[s.id][1] & ERR_ALERT
                     and s.table.decode(item.address, replies[s.id][0])["Goal Position"] != s.goal_raw(targets_deg[s.name])]
            if not wrong:
                return
            if attempt == 0:
                log.warning("%s: goal position not taken; sending it again", self._names(wrong))
                self._send_goals(wrong, targets_deg)
        raise ProtocolError(self._names(wrong), f"the servos did not take their goal positions "
                            f"{[targets_deg[s.name] for s in wrong]} deg after two sync writes on {self.port}")

    def _poll(self, servos: list[Servo], move: "_Move") -> dict[str, tuple[bool, float]]:
        """One Sync Read of Moving..Present Position; handles alerts; {name: (moving, deg)}."""
        first, last = servos[0].table[_MOTION_FIRST], servos[0].table[_MOTION_LAST]
        length = last.address + last.size - first.address
        replies = self._sync_read(first.address, length, servos)
        state = {}
        for s in servos:
            data, err = replies[s.id]
            values = s.table.decode(first.address, data)
            state[s.name] = (bool(values["Moving"]), s.observe(values["Present Position"]))
            if err & ERR_ALERT and self._on_alert(s, move):
                state[s.name] = (True, state[s.name][1])  # recovered: its reading is stale, poll again
        return state

    def _on_alert(self, servo: Servo, move: "_Move") -> bool:
        """Examine a servo that set the alert bit; returns True if it was rebooted."""
        regs = servo.read(self._link, "Torque Enable", "Hardware Error Status")
        hw_error = regs["Hardware Error Status"]
        latched = hw_error and (not regs["Torque Enable"] or hw_error & servo.shutdown_mask)
        if not latched:
            if hw_error and move.warned.get(servo.name) != hw_error:
                log.warning("axis %s: hardware warning %s, torque still on", servo.name,
                            ", ".join(decode_hardware_error(hw_error)))
                move.warned[servo.name] = hw_error
            return False
        target = move.targets[servo.name]
        if servo.name in move.recovered:
            raise servo.fault(self._link, hw_error, f"again after a reboot and one retry of the move to {target:g} deg")
        move.recovered.add(servo.name)
        self.recoveries.append(servo.recover(self._link, self.clock, hw_error))
        if move.goals_sent:
            # Retry the move once, for this servo alone.
            item = servo.table["Goal Position"]
            self._link.write(servo.id, item.address, item.to_bytes(servo.goal_raw(target)))
            self._sleep(self._predict(servo, target))
        return True

    def _wait_arrival(self, servos: list[Servo], move: "_Move", deadline: float, timeout_s: float,
                      profile_end: float, still: dict[str, tuple[float, float]]) -> dict[str, float]:
        """Poll until every axis has arrived: every :data:`WATCH_INTERVAL_S` until
        ``profile_end`` (bus clock), then every ``poll_interval_s``. ``still``: per axis, the
        position it stood at and since when (updated here); one that stands still short of its
        target for :data:`STALL_S` fails the move (:meth:`_stalled`)."""
        pending = list(servos)
        positions: dict[str, float] = {}
        now = self.clock.now()
        self._sleep(min(WATCH_INTERVAL_S, profile_end - now, deadline - now))
        while True:
            state = self._poll(pending, move)
            now = self.clock.now()
            for s in list(pending):
                moving, deg = state[s.name]
                positions[s.name] = deg
                if not moving and abs(deg - move.targets[s.name]) <= s.cfg.tolerance_deg:
                    pending.remove(s)
                elif moving or abs(deg - still[s.name][0]) > s.cfg.tolerance_deg:
                    still[s.name] = (deg, now)
            if not pending:
                return {s.name: positions[s.name] for s in servos}
            stalled = [s for s in pending if now - still[s.name][1] >= STALL_S]
            if stalled:
                raise self._stalled(stalled, move.targets, positions)
            if now >= deadline:
                detail = "; ".join(f"{s.name}: target {move.targets[s.name]:g} deg, at {positions[s.name]:.3f} deg"
                                   f"{' (moving)' if state[s.name][0] else ''}" for s in pending)
                raise DeviceTimeoutError(self._names(pending), f"did not arrive within {timeout_s:g} s: {detail}")
            gap = self.poll_interval_s if now >= profile_end else min(WATCH_INTERVAL_S, profile_end - now)
            self._sleep(min(gap, deadline - now))

    def _stalled(self, stalled: list[Servo], targets: Mapping[str, float], positions: Mapping[str, float]) -> MotionStalled:
        """The error for axes that stand still short of their targets, with what their Torque
        Enable and Hardware Error Status read; they are stopped first (goal := present), so
        that a torque switched back on does not send them on alone."""
        details, torque_off = [], []
        for s in stalled:
            try:
                regs = s.read(self._link, "Torque Enable", "Hardware Error Status")
            except DeviceError as exc:
                why = f"not moving (Torque Enable could not be read: {exc})"
            else:
                hw_error = regs["Hardware Error Status"]
                why = "not moving, torque on" if regs["Torque Enable"] else "torque off (Torque Enable reads 0)"
                if hw_error:
                    why += f", hardware error {', '.join(decode_hardware_error(hw_error))}"
                if not regs["Torque Enable"]:
                    torque_off.append(s)
            details.append(f"{s.name}: target {targets[s.name]:g} deg, at {positions[s.name]:.3f} deg, {why}")
        try:
            self._stop(stalled)
        except DeviceError as exc:
            log.error("%s: could not stop the stalled axes: %s", self.device, exc)
        self._torque_off.update(s.name for s in torque_off)
        if torque_off:
            return TorqueOff(self._names(stalled), f"cannot arrive, no progress for {STALL_S:g} s: {'; '.join(details)}; "
                             "the torque was switched off (by another program, or by hand?): opening the bus again "
                             "(any gonio command on the rig) switches it back on")
        return MotionStalled(self._names(stalled), f"cannot arrive, no progress for {STALL_S:g} s: {'; '.join(details)}; "
                             "blocked, or not following its goal?")

    def _refuse_torque_off(self, servos: list[Servo]) -> None:
        """An axis a move found with its torque off has its Torque Enable read again before
        the next goal: still off, the move is refused at once (nothing sent), rather than
        after another :data:`STALL_S`."""
        off = []
        for s in [s for s in servos if s.name in self._torque_off]:
            if s.read(self._link, "Torque Enable")["Torque Enable"]:
                self._torque_off.discard(s.name)
            else:
                off.append(s)
        if off:
            raise TorqueOff(self._names(off), "the torque is still off (Torque Enable reads 0): no goal was sent; "
                            "opening the bus again (any gonio command on the rig) switches it back on")

    def abort(self) -> None:
        """Abort every move and stream on this bus (a second Ctrl-C): each wait ends within
        :data:`ABORT_POLL_S` of the bus clock by stopping every axis where it is and raising
        :class:`~drivers.errors.MoveAborted`; no goal is sent from then on (``move`` and
        ``start_move`` raise it at once), and :meth:`close` stops the axes without parking
        them. Only sets a flag: safe from any thread and from a signal handler. :meth:`stop`
        still works."""
        self._aborted.set()

    @property
    def aborted(self) -> bool:
        """Whether :meth:`abort` was called."""
        return self._aborted.is_set()

    def _refuse_if_aborted(self) -> None:
        if self._aborted.is_set():
            raise MoveAborted(self.device, "the axes were aborted: no goal is sent (open the bus again to move)")

    def _sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass on the bus clock in slices of at most :data:`ABORT_POLL_S`;
        after :meth:`abort`, stop every axis where it is and raise MoveAborted instead."""
        end = self.clock.now() + seconds
        while True:
            if self._aborted.is_set():
                try:
                    self._stop(list(self._servos.values()))
                except DeviceError as exc:
                    raise MoveAborted(self.device, f"aborted, but not every axis could be stopped: {exc}") from exc
                raise MoveAborted(self.device, "aborted: every axis stopped where it was")
            left = end - self.clock.now()
            if left <= 0:
                return
            self.clock.sleep(min(left, ABORT_POLL_S))

    def positions_deg(self, timeout_s: float = 1.0) -> dict[str, float]:
        """Read-back joint positions, degrees, of every axis (one Sync Read of Present Position)."""
        return self._positions(list(self._servos.values()), timeout_s)

    def _positions(self, servos: list[Servo], timeout_s: float = 1.0) -> dict[str, float]:
        out, error = self._read_positions(servos, timeout_s)
        if error is not None:
            raise error
        return out

    def _read_positions(self, servos: list[Servo],
                        timeout_s: float = 1.0) -> tuple[dict[str, float], DeviceError | None]:
        """Positions of the servos that answer, and the error naming those that do not (or None)."""
        self._ensure_open()
        item = servos[0].table["Present Position"]
        with self._link.lock:
            replies, failed = self._read_each(item.address, item.size, servos, timeout_s)
        out = {}
        for s in servos:
            if s.id not in replies:
                continue
            data, err = replies[s.id]
            out[s.name] = s.observe(s.table.decode(item.address, data)["Present Position"])
            if err & ERR_ALERT:
                log.warning("axis %s: the servo reports a hardware alert (see status())", s.name)
        return out, self._unanswered(item.address, item.size, servos, failed) if failed else None

    # -- streamed moves (fly scans) ----------------------------------------------------------------
    def _profile_units(self, servo: Servo, velocity_deg_s: float | None,
                       acceleration_deg_s2: float | None, *, below_unit: bool = False) -> tuple[int, int]:
        """(velocity units, acceleration units) for a requested joint velocity and acceleration
        (None: the configured ones), rounded down; LimitError beyond the configured maxima or
        below one register unit — with ``below_unit`` (a straight path, whose slow axes may
        ask for less than a unit) anything > 0 is allowed and takes one unit. Sends nothing."""
        cfg, gear = servo.cfg, abs(servo.cfg.gear_ratio)
        units = []
        for value, maximum, per_unit, quantity, unit, configured in (
                (velocity_deg_s, cfg.max_velocity_deg_s, VELOCITY_UNIT_RPM * 6.0 / gear, "velocity", "deg/s",
                 servo.velocity_units),
                (acceleration_deg_s2, cfg.max_acceleration_deg_s2, ACCELERATION_UNIT_RPM2 / 10.0 / gear,
                 "acceleration", "deg/s^2", servo.acceleration_units)):
            if value is None:
                units.append(configured)
                continue
            value = float(value)
            lowest = 0.0 if below_unit else per_unit
            if not (lowest <= value <= maximum and value > 0):  # False for NaN too
                raise LimitError(f"axis {servo.name}", quantity, value, lowest if below_unit else per_unit, maximum, unit)
            units.append(max(1, min(math.floor(value / per_unit * (1 + _FLOOR_EPS)), configured, PROFILE_MAX_UNITS)))
        return units[0], units[1]

    @staticmethod
    def _per_axis(value, names: list[str], what: str) -> dict[str, float | None]:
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
        profile = {s.name: self._profile_units(s, velocities[s.name], accelerations[s.name],
                                               below_unit=path and velocities[s.name] is not None
                                               and accelerations[s.name] is not None) for s in servos}
        if not names:
            return StartedMove({}, {}, {}, {}, self.clock.now(), 0.0)
        self._ensure_open()
        self._refuse_if_aborted()
        move = _Move({k: float(v) for k, v in targets_deg.items()})
        with self._link.lock:
            state = self._poll(servos, move)
            start = {n: state[n][1] for n in names}
            distances = {s.name: s.goal_raw(move.targets[s.name]) + s.turn_offset_ticks - s.last_ticks for s in servos}
            travel = {n: move.targets[n] - start[n] for n in names}
            together = [s for s in servos if distances[s.name] != 0 and velocities[s.name] is not None
                        and accelerations[s.name] is not None]
            if len(together) >= 2 and path:
                requested = {s.name: (float(velocities[s.name]) / self._unit_deg(s, "velocity"),
                                      float(accelerations[s.name]) / self._unit_deg(s, "acceleration")) for s in together}
                maxima = {s.name: (min(s.velocity_units, s.effective_velocity_units), s.acceleration_units) for s in together}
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

    @staticmethod
    def _unit_deg(servo: Servo, quantity: str) -> float:
        """One register unit of Profile Velocity [deg/s] or Acceleration [deg/s²] at the joint."""
        gear = abs(servo.cfg.gear_ratio)
        return VELOCITY_UNIT_RPM * 6.0 / gear if quantity == "velocity" else ACCELERATION_UNIT_RPM2 / 10.0 / gear

    def _send_profiles(self, servos: list[Servo], units: Mapping[str, tuple[int, int]]) -> None:
        """One Sync Write of Profile Acceleration (108) and Profile Velocity (112), adjacent;
        ``units`` is {name: (acceleration, velocity)}."""
        acc, vel = servos[0].table["Profile Acceleration"], servos[0].table["Profile Velocity"]
        self._link.sync_write(acc.address, acc.size + vel.size,
                              {s.id: acc.to_bytes(units[s.name][0]) + vel.to_bytes(units[s.name][1]) for s in servos})
        for s in servos:
            if units[s.name] == (s.acceleration_units, s.velocity_units):
                self._profiled.discard(s.name)
            else:
                self._profiled.add(s.name)

    def _restore_profiles(self, servos: list[Servo]) -> None:
        """Write the configured profile back to the servos a :meth:`start_move` changed."""
        changed = [s for s in servos if s.name in self._profiled]
        if changed:
            self._send_profiles(changed, {s.name: (s.acceleration_units, s.velocity_units) for s in changed})

    def _confirm_profiles_and_goals(self, servos: list[Servo], profile: Mapping[str, tuple[int, int]],
                                    targets_deg: Mapping[str, float]) -> None:
        """Read Profile Acceleration..Goal Position back (one Sync Read of 12 bytes); resends
        profile and goal once to a servo that disagrees (one with the alert bit ignores goals
        and is left to the stream)."""
        first, last = servos[0].table["Profile Acceleration"], servos[0].table["Goal Position"]
        length = last.address + last.size - first.address
        for attempt in range(2):
            replies = self._sync_read(first.address, length, servos)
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
        first, last = servos[0].table[_MOTION_FIRST], servos[0].table[_MOTION_LAST]
        length = last.address + last.size - first.address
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
                replies = self._sync_read(first.address, length, servos, windows=windows)
                positions, moving = {}, {}
                for s in servos:
                    data, err = replies[s.id]
                    values = s.table.decode(first.address, data)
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
                pending = [s for s in servos if moving[s.name] or (
                    goals[s.name] is not None and abs(positions[s.name] - goals[s.name]) > s.cfg.tolerance_deg)]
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
                if stalled:
                    raise self._stalled(stalled, goals, positions)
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

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop every axis where it is (goal := present position, one Sync Write).

        Safe to call from another thread while :meth:`stream_positions` runs (the link lock is
        taken between two samples): the stream then ends with the sample that sees the axes at
        rest at the stop positions (``setpoint_deg`` stays the last target sent).

        A servo that answers neither the Sync Read of the positions nor plain Reads cannot be
        stopped where it is: the others are stopped all the same, then the error names it.
        """
        self._stop(list(self._servos.values()), timeout_s)

    def _stop(self, servos: list[Servo], timeout_s: float = 1.0) -> None:
        with self._link.lock:
            positions, error = self._read_positions(servos, timeout_s)
            answered = [s for s in servos if s.name in positions]
            if answered:
                item = servos[0].table["Goal Position"]
                self._link.sync_write(item.address, item.size,
                                      {s.id: item.to_bytes(s.last_raw) for s in answered})
                for s in answered:
                    # The goal is now where it stood: a position stream that is running ends
                    # once the axes have come to rest there, rather than waiting for the old
                    # target until it times out (setpoint_deg stays the last move's target).
                    self._halted[s.name] = positions[s.name]
                    self._started.pop(s.name, None)
            if error is not None:
                raise error

    def park(self, timeout_s: float) -> dict[str, float]:
        """Move every axis to its ``park_deg``; returns the read-back positions."""
        return self.move({name: s.cfg.park_deg for name, s in self._servos.items()}, timeout_s)

    def status(self, timeout_s: float = 1.0) -> dict[str, ServoStatus]:
        """Per-axis model, firmware, position, temperature, voltage and hardware errors.

        ``timeout_s`` bounds the retries of each transaction (real time).
        """
        self._ensure_open()
        with self._link.lock:
            return {name: read_status(self._link, s, timeout_s) for name, s in self._servos.items()}

    # -- life cycle ----------------------------------------------------------------------------
    def _ensure_open(self) -> None:
        if self._closed:
            raise NotConnectedError(self.device, "the bus is closed")
        if not self._configured:
            raise NotConnectedError(self.device, "the bus is open but its servos are not configured (configure())")

    def close_axes(self, names: Iterable[str]) -> None:
        """Leave the named axes safe: stop, then park or torque off as configured. Never raises."""
        servos = [self._servos[n] for n in names]
        if self._closed or not servos:
            return
        with self._link.lock:
            try:
                self._stop(servos)
            except NotConnectedError as exc:
                log.warning("dynamixel bus %s: cannot stop axes on close: %s", self.port, exc)
                return
            except Exception as exc:  # a dead servo must not keep the others from being made safe
                log.warning("dynamixel bus %s: stopping on close failed: %s", self.port, exc)
            parking = [s for s in servos if s.cfg.on_close == "park"]
            if parking and self._aborted.is_set():  # aborted: the axes stay where they were stopped
                log.info("dynamixel bus %s: aborted, so %s not parked on close", self.port,
                         ", ".join(s.name for s in parking))
                parking = []
            if parking:
                targets = {s.name: s.cfg.park_deg for s in parking}
                try:
                    timeout = max(self._predict(s, targets[s.name]) for s in parking) + _CLOSE_MARGIN_S
                    self.move(targets, timeout)
                except Exception as exc:
                    log.warning("dynamixel bus %s: parking %s on close failed: %s", self.port,
                                ", ".join(targets), exc)
            for s in servos:
                if s.cfg.on_close == "torque-off":
                    try:
                        s.write(self._link, "Torque Enable", 0)
                    except NotConnectedError as exc:
                        log.warning("dynamixel bus %s: cannot release axes on close: %s", self.port, exc)
                        return
                    except Exception as exc:
                        log.warning("axis %s: torque off on close failed: %s", s.name, exc)

    def close(self) -> None:
        """Stop every axis, then park or torque off each as configured, and close the port.

        Never raises: failures on a broken port or a dead servo are logged.
        """
        if self._closed:
            return
        if not self._configured:  # nothing was changed here: nothing to undo
            self.release()
            return
        try:
            self.close_axes(list(self._servos))
        finally:
            self._closed = True
            self._link.close()

    def release(self) -> None:
        """Close the port and leave every servo as it is (no stop, no torque off): for a bench
        whose opening failed elsewhere, which must change nothing here. Never raises."""
        self._closed = True
        self._link.close()

    def __repr__(self) -> str:
        return f"DynamixelBus({self.port!r}, {self.baudrate}, axes={list(self._servos)})"

    @staticmethod
    def _names(servos: list[Servo]) -> str:
        return ("axis " if len(servos) == 1 else "axes ") + ", ".join(s.name for s in servos)
