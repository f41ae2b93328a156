"""What the Dynamixel bus tests share: axis configurations, and two servos on an emulated bus."""

from __future__ import annotations

from drivers.axis_config import AxisConfig
from drivers.dynamixel import DynamixelBus
from simulator.clock import VirtualClock
from simulator.emulators.dynamixel import DynamixelEmulator

BAUD = 57600
#: The two servos of :func:`two_servos`: id -> model.
SERVOS = {1: "XM430-W350", 2: "XL430-W250"}


def axis_config(name: str, dxl_id: int, model: str = "XM430-W350", *, bus: str = "arm", min_deg: float = -180.0,
                max_deg: float = 180.0, max_velocity_deg_s: float = 90.0, max_acceleration_deg_s2: float = 360.0,
                **kw) -> AxisConfig:
    """An axis on bus ``"arm"``; the limits are defaults that a test may change."""
    return AxisConfig(name=name, bus=bus, id=dxl_id, model=model, min_deg=min_deg, max_deg=max_deg,
                      max_velocity_deg_s=max_velocity_deg_s, max_acceleration_deg_s2=max_acceleration_deg_s2, **kw)


def two_servos(clock: VirtualClock, **emulator_kw) -> DynamixelEmulator:
    """The emulated bus with :data:`SERVOS` (close it, e.g. in a ``with``); ``emulator_kw``
    go to :class:`DynamixelEmulator` (e.g. ``faults``)."""
    return DynamixelEmulator(dict(SERVOS), clock=clock, **emulator_kw)


def zenith_and_azimuth(emu: DynamixelEmulator, clock: VirtualClock, cfg=axis_config, **bus_kw) -> DynamixelBus:
    """The bus driving :func:`two_servos` as axes ``zenith`` (id 1) and ``azimuth`` (id 2), configured by ``cfg``;
    ``bus_kw`` go to :class:`DynamixelBus` (e.g. ``reply_allowance_s``)."""
    return DynamixelBus(emu.port, BAUD, [cfg("zenith", 1), cfg("azimuth", 2, SERVOS[2])], clock=clock, **bus_kw)
