"""One emulated Dynamixel X-series servo: its control table in memory, trapezoidal motion
in time from Profile Velocity/Acceleration, and latched hardware errors.

Used by :class:`simulator.emulators.dynamixel.DynamixelEmulator`, which owns the bus.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Mapping

from drivers.dynamixel.control_table import (
    BAUD_RATES,
    EXTENDED_POSITION_LIMIT_TICKS,
    OPERATING_MODE_POSITION,
    RETURN_DELAY_UNIT_S,
    TICKS_PER_TURN,
    VELOCITY_UNIT_RPM,
    model_table,
)
from drivers.dynamixel.units import ticks_per_s, ticks_per_s2

from . import dynamixel_protocol as p

OVERLOAD, OVERHEATING, ELECTRICAL_SHOCK, MOTOR_ENCODER, INPUT_VOLTAGE = 1 << 5, 1 << 2, 1 << 4, 1 << 3, 1 << 0
#: Changes of motion kept for :meth:`SimServo.shaft_at` (a meter's window looks back less
#: than a second; a fly segment is one change, a stop-and-go move one).
TRACK_LENGTH = 64


class _Profile:
    """Rest-to-rest motion from ``start`` to ``goal`` ticks beginning at ``t0`` (seconds)."""

    def __init__(self, start: float, goal: float, t0: float, v: float, a: float):
        self.start, self.goal, self.t0 = start, goal, t0
        d = abs(goal - start)
        self.sign = 1.0 if goal >= start else -1.0
        if d == 0 or v <= 0:
            self.t_acc = self.t_flat = 0.0
            self.v = v
        elif a <= 0 or math.isinf(a):  # rectangular profile: constant velocity
            self.t_acc, self.t_flat, self.v, self.a = 0.0, d / v, v, math.inf
        elif d <= v * v / a:  # triangular
            self.t_acc, self.t_flat, self.v, self.a = math.sqrt(d / a), 0.0, math.sqrt(d * a), a
        else:
            self.t_acc, self.t_flat, self.v, self.a = v / a, d / v - v / a, v, a
        self.duration = 2 * self.t_acc + self.t_flat
        self.kind = 0 if d == 0 else (1 if self.t_acc == 0 else (2 if self.t_flat == 0 else 3))

    def at(self, t: float) -> tuple[float, float]:
        """Position (ticks) and velocity (ticks/s) at clock time ``t``."""
        tau = t - self.t0
        if tau >= self.duration:
            return self.goal, 0.0
        if tau <= 0:
            return self.start, 0.0
        ta, tf, v = self.t_acc, self.t_flat, self.v
        if tau < ta:
            s, vel = 0.5 * self.a * tau * tau, self.a * tau
        elif tau < ta + tf:
            s, vel = (0.5 * v * ta if ta else 0.0) + v * (tau - ta), v
        else:
            rest = self.duration - tau
            s, vel = abs(self.goal - self.start) - 0.5 * self.a * rest * rest, self.a * rest
        return self.start + self.sign * s, self.sign * vel


class SimServo:
    """One emulated servo: control-table memory, a shaft that moves in time, latched errors.

    Parameters
    ----------
    dxl_id : int
    model : str
        A model of :data:`drivers.dynamixel.control_table.MODELS`.
    firmware : int
        Firmware Version (6).
    position_ticks : int
        Present Position at start (any value: the servo may already count turns).
    temperature_C, voltage_V : float
        Present Temperature and Input Voltage (12 V for XM, 11.1 V for XL when None).
    registers : mapping of str to int
        Initial values overriding the table defaults (e.g. ``{"Baud Rate": 3}``).
    """

    def __init__(self, dxl_id: int, model: str = "XM430-W350", *, firmware: int = 46, position_ticks: int = 0,
                 temperature_C: float = 32.0, voltage_V: float | None = None,
                 registers: Mapping[str, int] | None = None):
        self.table = model_table(model)
        self.mem = bytearray(self.table.size)
        for item in self.table.items:
            if item.default is not None:
                self._set(item.name, item.default)
        self._set("ID", dxl_id)
        self._set("Firmware Version", firmware)
        for name, value in (registers or {}).items():
            self._set(name, value)
        self.shaft = float(position_ticks)  # physical shaft position in ticks, never wraps
        self.count_base = 0                 # Present Position = shaft - count_base + Homing Offset
        self._set("Goal Position", int(position_ticks))
        self._set("Present Temperature", round(temperature_C))
        self._set("Present Input Voltage", round((voltage_V or (11.1 if model.startswith("XL") else 12.0)) * 10))
        self.profile: _Profile | None = None
        self.latch_at: tuple[float, int] | None = None  # (time, bits) of a scheduled fault
        self.faults_on_move: list[int] = []             # bits latched midway through coming moves
        self.registered: bytes | None = None            # a REG_WRITE's parameters, until ACTION
        self.boot_until = -math.inf
        self.latched_bits = 0
        #: The shaft's recent motion, for :meth:`shaft_at`: (from time, profile or None, shaft
        #: then), one entry per change of motion (a start, a stop, a latch, a reboot).
        self.track: deque[tuple[float, _Profile | None, float]] = deque(maxlen=TRACK_LENGTH)
        self._mark(-math.inf)

    # -- registers ------------------------------------------------------------------------------
    def _set(self, name: str, value: int) -> None:
        item = self.table[name]
        self.mem[item.address:item.address + item.size] = item.to_bytes(int(value))

    def get(self, name: str) -> int:
        item = self.table[name]
        return item.to_signed(int.from_bytes(self.mem[item.address:item.address + item.size], "little"))

    @property
    def id(self) -> int:
        return self.get("ID")

    @property
    def baudrate(self) -> int:
        return BAUD_RATES.get(self.get("Baud Rate"), 0)

    @property
    def return_delay_s(self) -> float:
        return self.get("Return Delay Time") * RETURN_DELAY_UNIT_S

    def _mark(self, now: float) -> None:
        """Note a change of motion at ``now`` (the profile in force from then on, or rest)."""
        self.track.append((now, self.profile, self.shaft))

    def shaft_at(self, t: float) -> float:
        """The shaft [ticks, unrounded] at clock time ``t`` in the recent past (or now), from
        the motion noted since; call :meth:`update` to ``now`` first so that faults due by
        then have stopped it. Before the oldest entry kept: that entry's start."""
        for t0, profile, shaft in reversed(self.track):
            if t >= t0:
                return profile.at(t)[0] if profile is not None else shaft
        return self.track[0][2]

    def present_ticks(self) -> int:
        return round(self.shaft) - self.count_base + self.get("Homing Offset")

    def _reset_turns(self) -> None:
        self.count_base = math.floor(round(self.shaft) / TICKS_PER_TURN) * TICKS_PER_TURN

    # -- time -------------------------------------------------------------------------------------
    def update(self, now: float) -> None:
        """Advance motion to ``now``, fire scheduled faults, refresh the measured registers."""
        if self.latch_at and now >= self.latch_at[0]:
            t, bits = self.latch_at
            self._advance(t)
            self.latch(bits, t)
        self._advance(now)
        self._check_limits(now)
        velocity = 0.0
        moving = False
        if self.profile is not None:
            _, velocity = self.profile.at(now)
            moving = now < self.profile.t0 + self.profile.duration
        rpm_unit = VELOCITY_UNIT_RPM / 60.0 * TICKS_PER_TURN
        self._set("Present Position", self.present_ticks())
        self._set("Present Velocity", round(velocity / rpm_unit))
        self._set("Moving", int(moving))
        kind = self.profile.kind if self.profile else 0
        arrived = not moving and abs(self.get("Goal Position") - self.present_ticks()) <= 1
        self._set("Moving Status", (kind << 4) | (0b10 if moving else 0) | int(arrived))
        self._set("Realtime Tick", int(now * 1000) % 32768)
        if self.profile is not None:
            self._set("Position Trajectory",
                      round(self.profile.at(now)[0]) - self.count_base + self.get("Homing Offset"))

    def _advance(self, now: float) -> None:
        if self.profile is not None:
            self.shaft = self.profile.at(now)[0]
            if now >= self.profile.t0 + self.profile.duration:
                self.profile = None

    def _check_limits(self, now: float) -> None:
        conditions = 0
        if self.get("Present Temperature") > self.get("Temperature Limit"):
            conditions |= OVERHEATING
        if not self.get("Min Voltage Limit") <= self.get("Present Input Voltage") <= self.get("Max Voltage Limit"):
            conditions |= INPUT_VOLTAGE
        if conditions & self.get("Shutdown"):
            self.latch(conditions & self.get("Shutdown"), now)
        # A condition outside the Shutdown mask is reported while it lasts but does not latch.
        self._set("Hardware Error Status", self.latched_bits | conditions)

    def latch(self, bits: int, now: float) -> None:
        """Latch a hardware error: torque off, motion frozen, goals ignored, until a reboot."""
        self._advance(now)
        self.profile = None
        self._mark(now)
        self.latch_at = None
        self.latched_bits |= bits
        self._set("Hardware Error Status", self.get("Hardware Error Status") | bits)
        self._set("Torque Enable", 0)

    @property
    def latched(self) -> bool:
        return bool(self.latched_bits)

    def err(self) -> int:
        """The ERR byte's alert bit for this servo's statuses."""
        return p.ERR_ALERT if self.get("Hardware Error Status") else 0

    # -- instructions -------------------------------------------------------------------------------
    def read(self, address: int, length: int, now: float) -> tuple[int, bytes]:
        """ERR byte and data for a Read; out-of-table reads are refused (access error)."""
        if length < 1 or address + length > len(self.mem):
            return p.ERR_ACCESS, b""
        self.update(now)
        return self.err(), bytes(self.mem[address:address + length])

    def write(self, address: int, data: bytes, now: float) -> int:
        """Apply a Write; returns the ERR number (0 when accepted), checking everything first."""
        self.update(now)
        end = address + len(data)
        touched = [it for it in self.table.items if it.address < end and address < it.address + it.size]
        if not touched or end > len(self.mem):
            return p.ERR_ACCESS
        values = {}
        for it in touched:
            if it.address < address or it.address + it.size > end:
                return p.ERR_DATA_LENGTH  # a write must cover whole items
            if not it.writable or (it.area == "EEPROM" and self.get("Torque Enable")):
                return p.ERR_ACCESS
            off = it.address - address
            value = it.to_signed(int.from_bytes(data[off:off + it.size], "little"))
            if (it.low is not None and value < it.low) or (it.high is not None and value > it.high):
                return p.ERR_DATA_RANGE
            values[it.name] = value
        if "Goal Position" in values:
            goal = values["Goal Position"]
            if self.get("Operating Mode") == OPERATING_MODE_POSITION:
                if not self.get("Min Position Limit") <= goal <= self.get("Max Position Limit"):
                    return p.ERR_DATA_LIMIT
            elif abs(goal) > EXTENDED_POSITION_LIMIT_TICKS:
                return p.ERR_DATA_LIMIT
        for name, value in values.items():
            self._apply(name, value, now)
        return 0

    def _apply(self, name: str, value: int, now: float) -> None:
        if name == "Goal Position" and self.latched:
            return  # ignored silently until a reboot
        if name == "Torque Enable" and value and self.latched:
            return
        self._set(name, value)
        if name == "Operating Mode":
            self._set("Profile Velocity", 0)
            self._set("Profile Acceleration", 0)
            if value == OPERATING_MODE_POSITION:
                self._reset_turns()
        elif name == "Torque Enable":
            if value:
                if self.get("Operating Mode") == OPERATING_MODE_POSITION:
                    self._reset_turns()
                self._set("Goal Position", self.present_ticks())  # torque on holds where it is
            else:
                self._advance(now)
                self.profile = None
                self._mark(now)
        elif name == "Goal Position" and self.get("Torque Enable"):
            self._start_motion(value, now)

    def _start_motion(self, goal: int, now: float) -> None:
        self._advance(now)
        vel_limit = ticks_per_s(self.get("Velocity Limit"))
        pv = self.get("Profile Velocity")
        v = min(ticks_per_s(pv), vel_limit) if pv else vel_limit
        pa = self.get("Profile Acceleration")
        a = ticks_per_s2(pa) if pa else math.inf
        goal_shaft = goal + self.count_base - self.get("Homing Offset")
        self.profile = _Profile(self.shaft, goal_shaft, now, v, a)
        self._mark(now)
        if self.faults_on_move and self.profile.duration > 0:
            self.latch_at = (now + 0.5 * self.profile.duration, self.faults_on_move.pop(0))

    def reboot(self, now: float, boot_time_s: float) -> None:
        """RAM back to defaults, latched errors cleared, turn count reset to one turn."""
        self.update(now)
        self.profile = None
        self._mark(now)
        self.latch_at = None
        keep = {it.name: self.get(it.name) for it in self.table.items if it.area == "EEPROM"}
        keep.update({n: self.get(n) for n in ("Present Temperature", "Present Input Voltage")})
        for it in self.table.items:
            self._set(it.name, it.default if it.default is not None else 0)
        for name, value in keep.items():
            self._set(name, value)
        self.latched_bits = 0
        self._reset_turns()
        self._set("Goal Position", self.present_ticks())
        self.boot_until = now + boot_time_s

    def clear_multi_turn(self, now: float) -> int:
        self.update(now)
        if self.profile is not None:
            return p.ERR_RESULT_FAIL  # only while stopped
        self._reset_turns()
        return 0
