"""A virtual bench: an emulator on a pty for every serial device a rig names.

``EmulatedBench(rig)`` starts a Dynamixel bus emulator per ``[bus.*]`` (one servo per axis,
of the axis's model, starting at its park position), a Keithley 6485 or Newport 1830-C
emulator for the ``[detector]`` (on the rig's ``line_frequency_hz`` or ``sample_period_s``)
and a shutter emulator for a ``serial-shutter`` light, and gives :attr:`rig` — a copy of
the rig whose ports point at the ptys. Real drivers opened on that rig talk to the
emulators byte for byte.

With physics (the default) the meter's input comes from the simulated photocell of
:mod:`simulator.photocell` at the positions the emulated servos have actually reached, with
the shutter's state as the light's, and the rig's ``[sample]`` as the BRDF: a whole campaign
can run through the real drivers, the real SDK and real serial framing against a simulated
world.

A meter's conversion integrates: the emulators ask :meth:`EmulatedBench._reading` for the
mean over the window that ends at a time (the Keithley's integration, each of the Newport's
samples). While the emulated servos move (their trapezoids in time on the shared clock, as
a start_move's Profile Velocity/Acceleration set them), the mean is taken over nodes in time
across the window, each at the positions the servos had then: the smear of a fly scan is
real on the wire-level bench too. A window in which nothing moved reads exactly as a single
reading at rest always has.
"""

from __future__ import annotations

import logging
import math
from contextlib import ExitStack
from dataclasses import replace

import numpy as np

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.dynamixel.control_table import BAUD_RATES
from drivers.dynamixel.units import angle_to_ticks, ticks_to_angle
from drivers.newport1830c import SAMPLE_PERIOD_S
from drivers.rig import RigConfig

from ..bench import photocell_model, simulated_world
from ..devices import SimulatedPhotocell
from ..photocell import noisy_current_a, photocurrent_a
from .dynamixel import DynamixelEmulator, SimServo
from .keithley6485 import Keithley6485Emulator
from .newport1830c import Newport1830CEmulator
from .reply_faults import ReplyFaults
from .shutter import ShutterEmulator

log = logging.getLogger(__name__)

#: Joint travel [deg] between two time nodes of a window's mean while the arms move (the
#: detector aperture's half angle is ~0.5 deg on the demo rig: a lobe is resolved).
NODE_TRAVEL_DEG = 0.02
#: Time nodes of a window's mean while moving: at least, at most.
MIN_NODES, MAX_NODES = 8, 256
#: Probes across a window that decide whether anything moved in it.
_PROBES = 5


class _ClockView:
    """A clock's time since a start, for the simulated world's lamp drift."""

    def __init__(self, clock: Clock):
        self._clock, self.t0 = clock, clock.now()

    def now(self) -> float:
        return self._clock.now() - self.t0

    def sleep(self, seconds: float) -> None:  # the world never sleeps here: the drivers do
        pass


class EmulatedBench:
    """Emulators for every serial device of ``rig``; a context manager.

    Parameters
    ----------
    rig : RigConfig
        The bench to emulate (simulated buses and devices are left as they are).
    clock : Clock
        The emulators' time: real time for interactive use, a VirtualClock shared with the
        drivers in tests.
    physics : bool
        Feed the meter from the simulated photocell (else it reads 0 A).
    bus_faults : ReplyFaults, optional
        Reply faults on every Dynamixel bus from its first reply on (each bus its own
        stream of draws: the seed plus the bus's index).
    pace_lines : bool
        The meter and the shutter send their replies at the line's baud rate, as on a wire
        (:attr:`~simulator.emulators.line.LineEmulator.pace`; real time, so for a bench on the
        system clock, as ``gonio emulate`` runs it).
    """

    def __init__(self, rig: RigConfig, *, clock: Clock = SYSTEM_CLOCK, physics: bool = True,
                 bus_faults: ReplyFaults | None = None, pace_lines: bool = False):
        self.source_rig = rig
        self.clock = clock
        self.buses: dict[str, DynamixelEmulator] = {}
        self.detector = None
        self.light = None
        self._stack = ExitStack()
        codes = {bps: code for code, bps in BAUD_RATES.items()}
        ports = {}
        try:
            for bus in rig.buses.values():
                if bus.driver == "simulated":
                    continue
                servos = [SimServo(a.id, a.model, position_ticks=angle_to_ticks(a, a.park_deg),
                                   registers={"Baud Rate": codes[bus.baudrate]})
                          for a in rig.axes.values() if a.bus == bus.name]
                faults = None
                if bus_faults is not None and bus_faults.active:
                    seed = None if bus_faults.seed is None else bus_faults.seed + len(self.buses)
                    faults = replace(bus_faults, seed=seed)
                emu = self._stack.enter_context(DynamixelEmulator(servos, baudrate=bus.baudrate, clock=clock,
                                                                  faults=faults))
                self.buses[bus.name] = emu
                ports[f"bus.{bus.name}"] = emu.port
            self._photocell = None
            if physics and rig.detector is not None:
                world = simulated_world(rig)
                world.clock = _ClockView(clock)
                self._photocell = SimulatedPhotocell(world, photocell_model(rig))
            if rig.detector is not None and rig.detector.driver in ("keithley6485", "newport1830c"):
                emu_cls = Keithley6485Emulator if rig.detector.driver == "keithley6485" else Newport1830CEmulator
                o = rig.detector.options
                # the rig's timing, as the drivers opened on it get it: the mains, the sample period
                timing = ({"line_frequency_hz": o.get("line_frequency_hz", 50)} if emu_cls is Keithley6485Emulator
                          else {"sample_period_s": o.get("sample_period_s", SAMPLE_PERIOD_S)})
                self.detector = self._stack.enter_context(emu_cls(self._reading, clock=clock, **timing))
                ports["detector"] = self.detector.port
            if rig.light is not None and rig.light.driver == "serial-shutter":
                self.light = self._stack.enter_context(ShutterEmulator(clock=clock))
                ports["light"] = self.light.port
            for line in (self.detector, self.light):
                if line is not None:
                    line.pace = pace_lines
        except BaseException:
            self._stack.close()
            raise
        self.ports = ports
        self.rig = rig.with_ports(ports)

    def joints_deg(self) -> dict[str, float]:
        """Where the emulated servos are now, as joint angles [deg]."""
        out = {}
        for name, axis in self.source_rig.axes.items():
            emu = self.buses.get(axis.bus)
            if emu is not None:
                out[name] = ticks_to_angle(axis, emu.peek(axis.id, "Present Position"))
        return out

    def joints_at(self, times_s) -> dict[str, list[float]]:
        """Where the emulated servos were at each clock time of ``times_s`` (recent past or
        now), as joint angles [deg], from their profiles (unrounded: the shafts)."""
        out = {}
        for name, axis in self.source_rig.axes.items():
            emu = self.buses.get(axis.bus)
            if emu is not None:
                out[name] = [ticks_to_angle(axis, t) for t in emu.positions_at(axis.id, times_s)]
        return out

    def irradiance_w_m2(self, t_s: float, *, light_on: bool | None = None) -> float:
        """E⊥ at the sample [W/m²] at clock time ``t_s`` (the lamp's drift and warm-up then),
        with the light as it is now (0 with the shutter closed), or as ``light_on`` says."""
        assert self._photocell is not None, "irradiance_w_m2 needs the simulated photocell (physics=True)"
        world = self._photocell.world
        assert isinstance(world.clock, _ClockView)  # as __init__ set it
        if light_on is None:
            light_on = self.light is None or self.light.state == "OPEN"
        if not light_on:
            return 0.0
        t_view = t_s - world.clock.t0
        return world.lamp.intensity(t_view, world.light_on_since_s) / world.geometry.light_distance_m ** 2

    def _reading(self, now_s: float, window_s: float = 0.0) -> float:
        """The meter's input: photocurrent [A] (or, for the power meter, optical power [W]).

        Without ``window_s``: at the servos' present positions. With it: the mean over
        ``[now_s - window_s, now_s]`` (module notes), with shot noise for that window.
        """
        if self._photocell is None:
            return 0.0
        assert self.source_rig.detector is not None  # the photocell is made only for a rig with a detector
        world = self._photocell.world
        world.light_on = self.light is None or self.light.state == "OPEN"
        current = None
        if window_s > 0:
            current = self._moving_mean_a(now_s, window_s)
        if current is None:  # at rest: exactly the reading it always was
            world.joints.update(self.joints_deg())
            current, _ = self._photocell.current_a()
        if self.source_rig.detector.driver == "newport1830c":
            return current / self._photocell.cell.responsivity_a_per_w
        return current

    def _moving_mean_a(self, end_s: float, window_s: float) -> float | None:
        """The noisy mean photocurrent [A] over the window, or None if nothing moved in it."""
        probes = [end_s - window_s * k / (_PROBES - 1) for k in range(_PROBES)]
        at = self.joints_at(probes)
        travel = max((max(v) - min(v) for v in at.values()), default=0.0)
        if travel <= 1e-9:
            return None
        n = min(MAX_NODES, max(MIN_NODES, math.ceil(travel / NODE_TRAVEL_DEG)))
        times = [end_s - window_s + (j + 0.5) * window_s / n for j in range(n)]
        nodes = self.joints_at(times + [end_s - 0.5 * window_s])
        assert self._photocell is not None  # _reading returns early without it
        world, cell = self._photocell.world, self._photocell.cell
        configs = []
        for j in range(n + 1):
            world.joints.update({name: v[j] for name, v in nodes.items()})
            configs.append(world.configuration_deg())
        mid = configs.pop()  # the window's middle: its sample (a changer) and its noise key
        phi_i, theta_i, phi_o, theta_o = (np.asarray(c) for c in zip(*configs))
        mean = float(np.mean(photocurrent_a(world.sample.model, world.geometry, cell, phi_i, theta_i, phi_o, theta_o,
                                            self.irradiance_w_m2(end_s - 0.5 * window_s))))
        noisy = noisy_current_a(mean, replace(cell, integration_s=window_s), world.sample.seed, *mid, index=0)
        world.joints.update({name: v[-2] for name, v in nodes.items()})  # the window's last node
        return float(noisy)

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> "EmulatedBench":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
