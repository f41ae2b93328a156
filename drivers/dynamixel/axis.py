"""One Dynamixel joint on a bus (the :class:`~drivers.roles.Axis` role).

An axis is a view onto its :class:`~drivers.dynamixel.bus.DynamixelBus`: it moves through
the bus (so its lock, fault recovery and verification apply), and closing it makes only this
joint safe; the port stays open until the bus is closed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..errors import ClosesSafely

if TYPE_CHECKING:
    from .bus import DynamixelBus
    from .servo import Servo


class DynamixelAxis(ClosesSafely):
    """A joint driven by one X-series servo; angles in degrees at the joint.

    Attributes
    ----------
    name : str
    min_deg, max_deg : float
        Soft limits, degrees.
    config : AxisConfig
        The axis's configuration.
    """

    def __init__(self, bus: "DynamixelBus", servo: "Servo") -> None:
        self._bus = bus
        self._servo = servo
        self.config = servo.cfg
        self.name = servo.cfg.name
        self.device = bus._link.device(servo.id)  # "axis NAME (id N on PORT)"
        self.min_deg = servo.cfg.min_deg
        self.max_deg = servo.cfg.max_deg

    @property
    def id(self) -> int:
        """The servo's bus id."""
        return self._servo.id

    def check(self, target_deg: float) -> None:
        """Raise :class:`~drivers.errors.LimitError` if ``target_deg`` is outside the limits; never moves."""
        self._bus.check({self.name: target_deg})

    def position_deg(self, timeout_s: float = 1.0) -> float:
        """Read-back joint position, degrees (one Read of Present Position)."""
        servo = self._servo
        self._bus._ensure_open()
        with self._bus._link.lock:
            raw = servo.read(self._bus._link, "Present Position", timeout_s=timeout_s)["Present Position"]
        return servo.observe(raw)

    def setpoint_deg(self) -> float | None:
        """The last commanded target, degrees, or None before the first move."""
        return self._servo.setpoint_deg

    def move_to(self, target_deg: float, timeout_s: float) -> float:
        """Move, wait for arrival, verify; returns the read-back position in degrees."""
        return self._bus.move({self.name: target_deg}, timeout_s)[self.name]

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop where it is: Goal Position := Present Position (one Write)."""
        servo = self._servo
        bus = self._bus
        bus._ensure_open()
        with bus._link.lock:
            raw = servo.read(bus._link, "Present Position", timeout_s=timeout_s)["Present Position"]
            servo.observe(raw)
            servo.write(bus._link, "Goal Position", raw, timeout_s=timeout_s)

    def close(self) -> None:
        """Stop, then park or torque off as configured; the bus's port stays open. Never raises."""
        self._bus.close_axes([self.name])

    def __repr__(self) -> str:
        return f"DynamixelAxis({self.name!r}, id={self.id}, port={self._bus.port!r})"
