"""Per-servo state and set-up: configuration, multi-turn bookkeeping, fault recovery.

:class:`Servo` is internal to :class:`~drivers.dynamixel.bus.DynamixelBus`; it knows one
servo's config and control table and does the register-level work the bus needs, through
the bus's :class:`~drivers.dynamixel.link.SdkLink`.

Multi-turn bookkeeping: in Extended Position Control Mode the servo counts turns, but a
reboot or power-on resets Present Position to one turn (0-4095 plus Homing Offset; e-manual,
Operating Mode(11) note). After the reboot that clears an overload the driver would
otherwise see the joint jump by whole motor turns and drive it round to the old goal, so
the servo keeps ``turn_offset_ticks``, a multiple of 4096 added to every reading and
subtracted from every goal, chosen so the reading stays continuous.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from ..axis_config import AxisConfig, AxisConfigError
from ..clock import Clock
from ..errors import DeviceTimeoutError, HardwareFault, NotConnectedError, ProtocolError
from .control_table import (
    EXTENDED_POSITION_LIMIT_TICKS,
    OPERATING_MODE_EXTENDED_POSITION,
    TICKS_PER_TURN,
    ModelTable,
    decode_hardware_error,
    model_name,
    model_table,
)
from .link import SdkLink
from .units import angle_to_ticks, profile_acceleration_units, profile_velocity_units, ticks_to_angle

log = logging.getLogger(__name__)

_TIME_BASED_PROFILE = 0b100  # Drive Mode bit 2: Profile Velocity would be read as milliseconds
REBOOT_SETTLE_S = 0.5  # the servo does not answer while its firmware restarts


@dataclass(frozen=True)
class Recovery:
    """One reboot the driver did to clear a latched hardware error (for logs and reports)."""

    axis: str
    id: int
    errors: tuple[str, ...]
    time_s: float


@dataclass
class Servo:
    """One configured servo on a bus (internal)."""

    cfg: AxisConfig
    table: ModelTable = field(init=False)
    velocity_units: int = field(init=False)
    acceleration_units: int = field(init=False)
    effective_velocity_units: int = field(init=False)
    turn_offset_ticks: int = 0
    last_ticks: int | None = None
    last_raw: int = 0
    setpoint_deg: float | None = None
    firmware: int | None = None
    shutdown_mask: int = 0

    def __post_init__(self) -> None:
        try:
            self.table = model_table(self.cfg.model)
        except KeyError as exc:
            raise AxisConfigError(self.cfg.name, "model", str(exc.args[0])) from None
        self.velocity_units = profile_velocity_units(self.cfg)
        self.acceleration_units = profile_acceleration_units(self.cfg)
        self.effective_velocity_units = self.velocity_units
        tick_deg = 360.0 / TICKS_PER_TURN / abs(self.cfg.gear_ratio)
        if self.cfg.tolerance_deg < tick_deg:
            # The goal itself is rounded to a tick and the servo settles within about one.
            raise AxisConfigError(self.cfg.name, "tolerance_deg", f"{self.cfg.tolerance_deg:g} deg is finer than "
                                  f"one motor tick, {tick_deg:.4g} deg at the joint")
        for key in ("min_deg", "max_deg"):
            ticks = angle_to_ticks(self.cfg, getattr(self.cfg, key))
            if abs(ticks) > EXTENDED_POSITION_LIMIT_TICKS:
                raise AxisConfigError(self.cfg.name, key, f"{getattr(self.cfg, key):g} deg is motor position "
                                      f"{ticks} ticks, beyond the servo's ±{EXTENDED_POSITION_LIMIT_TICKS} "
                                      "(±256 turns)")

    @property
    def name(self) -> str:
        return self.cfg.name

    @property
    def id(self) -> int:
        return self.cfg.id

    # -- conversions between the axis frame and the servo's registers -----------------------
    def goal_raw(self, target_deg: float) -> int:
        """Goal Position register value for a joint target (degrees)."""
        return angle_to_ticks(self.cfg, target_deg) - self.turn_offset_ticks

    def distance_ticks(self, target_deg: float) -> int:
        """Motor ticks from the last reading to a joint target (degrees): what a move to it travels."""
        # Every move and streamed move reads the positions before it predicts (configure reads too).
        assert self.last_ticks is not None, f"axis {self.name}: no position read yet"
        return self.goal_raw(target_deg) + self.turn_offset_ticks - self.last_ticks

    def observe(self, raw_ticks: int) -> float:
        """Record a Present Position reading; returns the joint angle in degrees."""
        self.last_raw = raw_ticks
        self.last_ticks = raw_ticks + self.turn_offset_ticks
        return ticks_to_angle(self.cfg, self.last_ticks)

    def read(self, link: SdkLink, first: str, last: str | None = None, timeout_s: float = 1.0) -> dict[str, int]:
        """Read the items from ``first`` through ``last`` in one transaction; {name: value}."""
        a, b = self.table[first], self.table[last or first]
        data, _ = link.read(self.id, a.address, b.address + b.size - a.address, timeout_s)
        return self.table.decode(a.address, data)

    def write(self, link: SdkLink, name: str, value: int, timeout_s: float = 1.0) -> int:
        """Write one item; returns the status ERR byte."""
        item = self.table[name]
        return link.write(self.id, item.address, item.to_bytes(value), timeout_s)

    # -- configuration ------------------------------------------------------------------------
    def check_model(self, link: SdkLink, model_number: int) -> None:
        """Raise :class:`NotConnectedError` if the pinged model is not the configured one."""
        if model_number != self.table.number:
            raise NotConnectedError(
                f"axis {self.name}", f"servo id {self.id} on {link.port_name} is {model_name(model_number)} "
                f"(model number {model_number}), but the config says {self.table.name} ({self.table.number})")

    def ensure_status_return_level(self, link: SdkLink) -> None:
        """Make the servo answer every instruction (Status Return Level 2), which verification needs."""
        try:
            level = self.read(link, "Status Return Level")["Status Return Level"]
        except DeviceTimeoutError:
            level = 0  # level 0 answers pings only
        if level == 2:
            return
        log.info("axis %s: Status Return Level %d -> 2 (id %d)", self.name, level, self.id)
        item = self.table["Status Return Level"]
        link.write_no_reply(self.id, item.address, item.to_bytes(2))
        if self.read(link, "Status Return Level")["Status Return Level"] != 2:
            raise ProtocolError(f"axis {self.name}", f"Status Return Level of id {self.id} on {link.port_name} "
                                "did not change to 2")

    def configure(self, link: SdkLink) -> int:
        """Torque off, Extended Position mode, profile from the config, goal := present, torque on.

        EEPROM items are written only when they differ (their write endurance is finite).
        Returns the Hardware Error Status found (0 when clean); with a nonzero status the
        servo is left with the torque off and nothing else changed.
        """
        self.ensure_status_return_level(link)
        self.firmware = self.read(link, "Firmware Version")["Firmware Version"]
        state = self.read(link, "Torque Enable", "Hardware Error Status")
        hw_error = state["Hardware Error Status"]
        if state["Torque Enable"]:
            self.write(link, "Torque Enable", 0)
        if hw_error:
            return hw_error
        modes = self.read(link, "Drive Mode", "Operating Mode")
        if modes["Drive Mode"] & _TIME_BASED_PROFILE:
            log.warning("axis %s: Drive Mode %d selects the time-based profile; switching to velocity-based",
                        self.name, modes["Drive Mode"])
            self.write(link, "Drive Mode", modes["Drive Mode"] & ~_TIME_BASED_PROFILE)
        if modes["Operating Mode"] != OPERATING_MODE_EXTENDED_POSITION:
            self.write(link, "Operating Mode", OPERATING_MODE_EXTENDED_POSITION)
        limits = self.read(link, "Velocity Limit", "Shutdown")
        self.shutdown_mask = limits["Shutdown"]
        self.effective_velocity_units = min(self.velocity_units, limits["Velocity Limit"]) or self.velocity_units
        if self.velocity_units > limits["Velocity Limit"]:
            log.warning("axis %s: max_velocity_deg_s %g needs Profile Velocity %d, above the servo's Velocity "
                        "Limit %d; it will move slower", self.name, self.cfg.max_velocity_deg_s,
                        self.velocity_units, limits["Velocity Limit"])
        # Profile Acceleration (108) and Profile Velocity (112) are adjacent: one write.
        acc = self.table["Profile Acceleration"]
        vel = self.table["Profile Velocity"]
        link.write(self.id, acc.address, acc.to_bytes(self.acceleration_units) + vel.to_bytes(self.velocity_units))
        raw = self.last_raw = self.read(link, "Present Position")["Present Position"]
        self.write(link, "Goal Position", raw)  # so torque-on holds here instead of jumping
        self.write(link, "Torque Enable", 1)
        return hw_error

    def unwrap_at_open(self, raw: int) -> None:
        """Choose the turn offset after power-on, when the reading is known only modulo one turn."""
        self.turn_offset_ticks = 0
        lo = angle_to_ticks(self.cfg, self.cfg.min_deg)
        hi = angle_to_ticks(self.cfg, self.cfg.max_deg)
        lo, hi = min(lo, hi), max(lo, hi)
        slack = abs(angle_to_ticks(self.cfg, self.cfg.tolerance_deg) - angle_to_ticks(self.cfg, 0.0))
        if lo - slack <= raw <= hi + slack:
            return
        candidates = [k for k in range(-256, 257) if lo - slack <= raw + k * TICKS_PER_TURN <= hi + slack]
        if not candidates:
            log.warning("axis %s: position %.2f deg (raw %d ticks) is outside its limits [%g, %g] deg",
                        self.name, ticks_to_angle(self.cfg, raw), raw, self.cfg.min_deg, self.cfg.max_deg)
            return
        k = min(candidates, key=abs)
        if len(candidates) > 1:
            log.warning("axis %s: limits span several motor turns; position after power-on is ambiguous, "
                        "taking %+d turn(s)", self.name, k)
        self.turn_offset_ticks = k * TICKS_PER_TURN
        log.info("axis %s: servo reads %d ticks after power-on; offset %+d turn(s) into the limits",
                 self.name, raw, k)

    def unwrap_after_reboot(self, raw: int) -> None:
        """Choose the turn offset that keeps the reading continuous with the last one."""
        if self.last_ticks is None:
            self.unwrap_at_open(raw)
            return
        k = round((self.last_ticks - raw) / TICKS_PER_TURN)
        if k:
            log.info("axis %s: reboot reset the turn count; offset %+d turn(s)", self.name, k)
        self.turn_offset_ticks = k * TICKS_PER_TURN

    def recover(self, link: SdkLink, clock: Clock, hw_error: int) -> Recovery:
        """Reboot to clear a latched hardware error, then re-apply the configuration.

        Raises
        ------
        HardwareFault
            If the error is back right after the reboot.
        """
        errors = decode_hardware_error(hw_error)
        log.warning("axis %s: hardware error %s (status 0x%02X) on id %d at %s; rebooting the servo",
                    self.name, ", ".join(errors), hw_error, self.id, link.port_name)
        # A reboot is sent once, never retried (not idempotent: drivers.dynamixel.retry). Its
        # status lost or garbled, it may not have arrived at all: then, and only then, an error
        # still latched after it earns one more reboot before it counts as persisting.
        for reboots in (1, 2):
            acknowledged = link.reboot(self.id) is not None
            clock.sleep(REBOOT_SETTLE_S)
            link.ping(self.id, timeout_s=2.0)
            left = self.configure(link)
            if not left or acknowledged or reboots == 2:
                break
            log.warning("axis %s: no status to the reboot and the error is still latched; rebooting again", self.name)
        if left:
            raise self.fault(link, left, "persists after a reboot")
        self.unwrap_after_reboot(self.last_raw)
        self.observe(self.last_raw)
        return Recovery(self.name, self.id, errors, clock.now())

    def fault(self, link: SdkLink, hw_error: int, what: str) -> HardwareFault:
        errors = ", ".join(decode_hardware_error(hw_error)) or "none"
        return HardwareFault(f"axis {self.name}", f"hardware error {errors} (Hardware Error Status "
                             f"0x{hw_error:02X}) {what}; servo id {self.id} on {link.port_name}")
