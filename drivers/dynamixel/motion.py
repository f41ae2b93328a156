"""Moving the servos of one bus together and waiting for them to arrive (the motion layer of a bus).

:class:`BusMotion` is the layer of :class:`~drivers.dynamixel.bus.DynamixelBus` that moves.
A move is a Sync Read of the start positions (for the prediction, and to clear a fault
latched while idle), one Sync Write of every goal position, a Sync Read of the goals back (a
Sync Write has no status, so a servo that missed it would otherwise only show up as a
timeout), then sleeps on the injected clock through the predicted trapezoidal profile time
with a Sync Read of Moving and Present Position every :data:`WATCH_INTERVAL_S` (the SDK
busy-waits on every reply, so polling a moving servo in a tight loop would burn a core), then
such Sync Reads at ``poll_interval_s`` until every axis is within its tolerance and stopped,
or the timeout passes. Every wait is the abort-aware one of :class:`~.core.BusCore`.

A move that cannot arrive fails fast (a stream waiting for arrival too: :mod:`.streaming`
uses :meth:`BusMotion._stalled`): an axis short of its target that stands still (not Moving,
within its tolerance of where it stood) for :data:`STALL_S` is stopped and its Torque Enable
and Hardware Error Status read; the move raises :class:`~drivers.errors.TorqueOff` (torque
switched off, e.g. by another program: waiting or retrying cannot help) or
:class:`~drivers.errors.MotionStalled` naming the axis, its target, its position and what was
read, instead of waiting out the timeout. A later move of an axis found with its torque off
reads Torque Enable first and, still off, is refused at once.

A servo whose status carries the hardware alert is examined; a latched error (overload,
overheating, ...) is cleared by a reboot, the servo is reconfigured and the move retried
once for it; a second fault raises :class:`~drivers.errors.HardwareFault`.

A move restores the configured profile first, where a streamed move (:mod:`.streaming`)
changed it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Mapping

from ..errors import (
    DeviceError,
    DeviceTimeoutError,
    MotionStalled,
    ProtocolError,
    TorqueOff,
    check_timeout,
)
from .control_table import ERR_ALERT, decode_hardware_error
from .core import BusCore
from .servo import Servo
from .sync_read import sync_read
from .units import profile_time_s

log = logging.getLogger(__name__)

_MOTION_FIRST, _MOTION_LAST = "Moving", "Present Position"  # 122..135, one block per poll
#: Bus-clock seconds between the progress polls of a move while its profile runs: an axis that
#: does not move is seen then, not only after the profile (one Sync Read a second costs nothing).
WATCH_INTERVAL_S = 1.0
#: Bus-clock seconds an axis short of its target may stand still (not Moving, within its
#: tolerance of where it stood) before the move fails (TorqueOff / MotionStalled) rather than
#: waiting for its timeout. A joint slower than tolerance_deg per STALL_S would be taken for stalled.
STALL_S = 2.0


def motion_block(servos: list[Servo]) -> tuple[int, int]:
    """(address, length) of Moving..Present Position, the block every arrival poll and stream sample reads."""
    first, last = servos[0].table[_MOTION_FIRST], servos[0].table[_MOTION_LAST]
    return first.address, last.address + last.size - first.address


@dataclass
class ProfileMove:
    """Book-keeping of one move: targets, which axes were rebooted, warnings already logged."""

    targets: dict[str, float]
    recovered: set[str] = field(default_factory=set)
    warned: dict[str, int] = field(default_factory=dict)
    goals_sent: bool = False


class BusMotion(BusCore):
    """Moves of the axes of one bus: :meth:`move` and :meth:`park` (module notes)."""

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
        move = ProfileMove({k: float(v) for k, v in targets_deg.items()})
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
        return profile_time_s(servo.distance_ticks(target_deg), servo.effective_velocity_units,
                              servo.acceleration_units)

    def _send_goals(self, servos: list[Servo], targets_deg: Mapping[str, float]) -> None:
        item = servos[0].table["Goal Position"]
        self._link.sync_write(item.address, item.size,
                              {s.id: item.to_bytes(s.goal_raw(targets_deg[s.name])) for s in servos})
        for s in servos:
            s.setpoint_deg = float(targets_deg[s.name])
            self._halted.pop(s.name, None)

    def _confirm_goals(self, servos: list[Servo], targets_deg: Mapping[str, float]) -> None:
        """Read the goals back (one Sync Read): a Sync Write has no status, so a servo that
        missed it would otherwise only show up as a timeout. Resends once to the servos that
        disagree; a servo with the alert bit is left to the arrival poll (it ignores goals)."""
        item = servos[0].table["Goal Position"]
        for attempt in range(2):
            replies = sync_read(self._link, self.clock, item.address, item.size, servos)
            wrong = [s for s in servos if not replies[s.id][1] & ERR_ALERT
                     and s.table.decode(item.address, replies[s.id][0])["Goal Position"]
                     != s.goal_raw(targets_deg[s.name])]
            if not wrong:
                return
            if attempt == 0:
                log.warning("%s: goal position not taken; sending it again", self._names(wrong))
                self._send_goals(wrong, targets_deg)
        raise ProtocolError(self._names(wrong), f"the servos did not take their goal positions "
                            f"{[targets_deg[s.name] for s in wrong]} deg after two sync writes on {self.port}")

    def _poll(self, servos: list[Servo], move: "ProfileMove") -> dict[str, tuple[bool, float]]:
        """One Sync Read of Moving..Present Position; handles alerts; {name: (moving, deg)}."""
        address, length = motion_block(servos)
        replies = sync_read(self._link, self.clock, address, length, servos)
        state = {}
        for s in servos:
            data, err = replies[s.id]
            values = s.table.decode(address, data)
            state[s.name] = (bool(values["Moving"]), s.observe(values["Present Position"]))
            if err & ERR_ALERT and self._on_alert(s, move):
                state[s.name] = (True, state[s.name][1])  # recovered: its reading is stale, poll again
        return state

    def _on_alert(self, servo: Servo, move: "ProfileMove") -> bool:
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

    def _wait_arrival(self, servos: list[Servo], move: "ProfileMove", deadline: float, timeout_s: float,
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

    def _stalled(self, stalled: list[Servo], targets: Mapping[str, float],
                 positions: Mapping[str, float]) -> MotionStalled:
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
            return TorqueOff(self._names(stalled), f"cannot arrive, no progress for {STALL_S:g} s: "
                             f"{'; '.join(details)}; "
                             "the torque was switched off (by another program, or by hand?): opening the bus again "
                             "(any gonio command on the rig) switches it back on")
        return MotionStalled(self._names(stalled), f"cannot arrive, no progress for {STALL_S:g} s: "
                             f"{'; '.join(details)}; blocked, or not following its goal?")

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

    def park(self, timeout_s: float) -> dict[str, float]:
        """Move every axis to its ``park_deg``; returns the read-back positions."""
        return self.move({name: s.cfg.park_deg for name, s in self._servos.items()}, timeout_s)

    # -- the profile registers (a streamed move sets its own; a move restores the configured one) --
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
