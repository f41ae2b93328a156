"""A bus of Dynamixel X-series servos that move together (the :class:`~drivers.roles.AxisGroup` role).

One :class:`DynamixelBus` owns one serial port. A move is a Sync Read of the start positions
(for the prediction, and to clear a fault latched while idle), one Sync Write of every goal
position, a Sync Read of the goals back (a Sync Write has no status, so a servo that missed
it would otherwise only show up as a timeout), then a sleep on the injected clock for the
predicted trapezoidal profile time (the SDK busy-waits on every reply, so polling a moving
servo in a loop would burn a core), then Sync Reads of Moving and Present Position at
``poll_interval_s`` until every axis is within its tolerance and stopped, or the timeout
passes.

Every Sync Read (start positions, goals read back, arrival polls, positions, stop) is sent
once, not retried: a servo whose reply is missing or garbled is then asked alone, with plain
Reads (:data:`ALONE_ROUNDS` rounds of the link's retries). One bad reply among four servos
so costs one plain Read, not the whole Sync Read again, and a noisy bus that spoils some
reply of most Sync Reads still moves. Only a servo that answers neither way fails the move,
and the error names it; :meth:`DynamixelBus.stop` still stops the servos that do answer.

A servo whose status carries the hardware alert is examined; a latched error (overload,
overheating, ...) is cleared by a reboot, the servo is reconfigured and the move retried
once for it; a second fault raises :class:`~drivers.errors.HardwareFault`.

Protocol facts: ROBOTIS e-manual, Protocol 2.0 and the X-series control tables; the SDK's
behaviour: docs/hardware.md.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Iterable, Mapping

from ..axis_config import AxisConfig, AxisConfigError
from ..clock import SYSTEM_CLOCK, Clock
from ..errors import ClosesSafely, DeviceError, DeviceTimeoutError, LimitError, NotConnectedError, ProtocolError, check_timeout
from .axis import DynamixelAxis
from .control_table import ERR_ALERT, decode_hardware_error
from .link import SdkLink, StatusRefused
from .servo import Recovery, Servo
from .status import ServoStatus, read_status
from .units import profile_time_s

log = logging.getLogger(__name__)

_MOTION_FIRST, _MOTION_LAST = "Moving", "Present Position"  # 122..135, one block per poll
_CLOSE_MARGIN_S = 2.0  # time allowed beyond the predicted profile when parking on close
#: Rounds of plain Reads (each with the link's retries) for a servo whose reply to a Sync Read
#: was missing or garbled, before it counts as not answering. Two: with 30 % of replies lost
#: one round fails once in 120 (0.3 ** 4), and a move makes a dozen such reads; two rounds
#: fail once in 15 000. A servo that is really gone costs 2 x (retries + 1) reply windows.
ALONE_ROUNDS = 2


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
    retries : int
        Extra attempts after a missing or corrupt reply.
    poll_interval_s : float
        Seconds between arrival polls once the predicted profile time has passed.
    reply_allowance_s : float, optional
        Extra real seconds for every reply window and retry settle
        (:class:`~drivers.dynamixel.link.SdkLink`); by default the link's own choice, which
        allows for the scheduler over a pseudo-terminal and nothing on a wire.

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
                 retries: int = 3, *, poll_interval_s: float = 0.02, reply_allowance_s: float | None = None):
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
        self._link = SdkLink(port, baudrate, retries=retries, names={s.id: s.name for s in self._servos.values()},
                             reply_allowance_s=reply_allowance_s)
        self.axes: dict[str, DynamixelAxis] = {name: DynamixelAxis(self, s) for name, s in self._servos.items()}
        self._link.open()
        try:
            with self._link.lock:
                for servo in self._servos.values():
                    self._open_servo(servo)
        except BaseException:
            self._link.close()
            self._closed = True
            raise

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

    def _open_servo(self, servo: Servo) -> None:
        try:
            model_number, _ = self._link.ping(servo.id)
        except DeviceTimeoutError as exc:
            raise NotConnectedError(f"axis {servo.name}", f"no Dynamixel answers at id {servo.id} on {self.port} at "
                                    f"{self.baudrate} baud ({exc}); check power, wiring, id and baud rate") from exc
        servo.check_model(self._link, model_number)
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
        """
        check_timeout(self.device, timeout_s)
        self.check(targets_deg)
        if not targets_deg:
            return {}
        self._ensure_open()
        servos = [self._servos[name] for name in targets_deg]
        move = _Move({k: float(v) for k, v in targets_deg.items()})
        with self._link.lock:
            deadline = self.clock.now() + timeout_s
            self._poll(servos, move)  # fresh positions for the prediction; clears stale faults
            predicted = max(self._predict(s, move.targets[s.name]) for s in servos)
            if predicted > timeout_s:
                raise DeviceTimeoutError(self._names(servos), f"the move needs {predicted:.3g} s by its profile, "
                                         f"more than the timeout {timeout_s:g} s; no goal was sent")
            self._send_goals(servos, move.targets)
            move.goals_sent = True
            self._confirm_goals(servos, move.targets)
            self.clock.sleep(predicted)
            return self._wait_arrival(servos, move, deadline, timeout_s)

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

    def _read_each(self, address: int, length: int, servos: list[Servo],
                   timeout_s: float = 1.0) -> tuple[dict[int, tuple[bytes, int]], list[tuple[Servo, DeviceError]]]:
        """One Sync Read, then plain Reads (retried) of the servos whose reply was missing or
        garbled: ``({id: (bytes, ERR byte)}, [(servo, error) for those that answered neither way])``.

        Each such servo gets :data:`ALONE_ROUNDS` rounds of plain Reads (a refusal, one).
        Nothing is raised for a servo (I/O errors of the port aside), so that the caller
        knows every servo that answered.
        """
        replies, missing = self._link.sync_read_answers(address, length, [s.id for s in servos])
        failed: list[tuple[Servo, DeviceError]] = []
        for s in servos:
            if s.id not in missing:
                continue
            for n in range(1, ALONE_ROUNDS + 1):
                try:
                    replies[s.id] = self._link.read(s.id, address, length, timeout_s)
                    break
                except (DeviceTimeoutError, ProtocolError) as exc:
                    if n == ALONE_ROUNDS or isinstance(exc, StatusRefused):
                        failed.append((s, exc))
                        break
                    log.info("%s: no valid reply to a sync read nor to a read alone (%s); asking again",
                             self._link.device(s.id), exc)
        return replies, failed

    def _unanswered(self, address: int, length: int, servos: list[Servo],
                    failed: list[tuple[Servo, DeviceError]]) -> DeviceError:
        """The error for servos that answered neither a Sync Read nor plain Reads; names them."""
        link = self._link
        what = (f"sync read {length} byte(s) at {address} from ids {[s.id for s in servos]}: no valid reply, "
                f"nor to {ALONE_ROUNDS} round(s) of reads alone; the last:")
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

    def _sync_read(self, address: int, length: int, servos: list[Servo],
                   timeout_s: float = 1.0) -> dict[int, tuple[bytes, int]]:
        """:meth:`_read_each`, raising for the servos that answered neither way."""
        replies, failed = self._read_each(address, length, servos, timeout_s)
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
            self.clock.sleep(self._predict(servo, target))
        return True

    def _wait_arrival(self, servos: list[Servo], move: "_Move", deadline: float, timeout_s: float) -> dict[str, float]:
        pending = list(servos)
        positions: dict[str, float] = {}
        while True:
            state = self._poll(pending, move)
            for s in list(pending):
                moving, deg = state[s.name]
                positions[s.name] = deg
                if not moving and abs(deg - move.targets[s.name]) <= s.cfg.tolerance_deg:
                    pending.remove(s)
            if not pending:
                return {s.name: positions[s.name] for s in servos}
            now = self.clock.now()
            if now >= deadline:
                detail = "; ".join(f"{s.name}: target {move.targets[s.name]:g} deg, at {positions[s.name]:.3f} deg"
                                   f"{' (moving)' if state[s.name][0] else ''}" for s in pending)
                raise DeviceTimeoutError(self._names(pending), f"did not arrive within {timeout_s:g} s: {detail}")
            self.clock.sleep(min(self.poll_interval_s, deadline - now))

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

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop every axis where it is (goal := present position, one Sync Write).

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
        try:
            self.close_axes(list(self._servos))
        finally:
            self._closed = True
            self._link.close()

    def __repr__(self) -> str:
        return f"DynamixelBus({self.port!r}, {self.baudrate}, axes={list(self._servos)})"

    @staticmethod
    def _names(servos: list[Servo]) -> str:
        return ("axis " if len(servos) == 1 else "axes ") + ", ".join(s.name for s in servos)
