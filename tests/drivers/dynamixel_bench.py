"""What the Dynamixel bus tests share: axis configurations, two servos on an emulated bus, and for the
stall and abort tests a long move, a clock that rings mid-wait and the goals the servos hold."""

from __future__ import annotations

from drivers.axis_config import AxisConfig
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.units import ticks_to_angle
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



def wide_axis_config(name: str, dxl_id: int, model: str = "XM430-W350", **kw) -> AxisConfig:
    """An :func:`axis_config` with wide limits and fast profiles (the fault tests: short moves in virtual time)."""
    return axis_config(name, dxl_id, model, **{"min_deg": -1100.0, "max_deg": 1100.0, "max_velocity_deg_s": 240.0,
                                               "max_acceleration_deg_s2": 3600.0, **kw})

#: A long move (the stall and abort tests): 900 deg at 120 deg/s, about 8 s of profile.
FAR_DEG, FAR_SPEED = 900.0, 120.0


def far_axis_config(name: str, dxl_id: int, model: str = "XM430-W350", **kw) -> AxisConfig:
    """An :func:`axis_config` whose limits allow :data:`FAR_DEG` at :data:`FAR_SPEED`."""
    return axis_config(name, dxl_id, model, **{"min_deg": -1000.0, "max_deg": 1000.0, "max_velocity_deg_s": FAR_SPEED,
                                               "max_acceleration_deg_s2": 1200.0, **kw})


class ClockWithAlarm(VirtualClock):
    """A VirtualClock that calls ``alarm()`` once, in the sleeping thread, when its time
    first reaches ``at_s`` (as a signal handler or another program would, mid-wait)."""

    def __init__(self):
        super().__init__()
        self.at_s, self.alarm, self.rang_at = None, None, None

    def sleep(self, seconds):
        super().sleep(seconds)
        if self.alarm is not None and self.now() >= self.at_s:
            alarm, self.alarm, self.rang_at = self.alarm, None, self.now()
            alarm()


def goal_deg(emu: DynamixelEmulator, bus: DynamixelBus, name: str) -> float:
    """The Goal Position the emulated servo of axis ``name`` holds, in joint degrees."""
    return ticks_to_angle(bus.axes[name].config, emu.peek(bus.axes[name].id, "Goal Position"))
