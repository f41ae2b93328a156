"""Open every device a rig names — real, emulated (real drivers on ptys) or simulated.

``open_bench(rig)`` returns a :class:`Bench`: ``axes`` (one :class:`~drivers.roles.AxisGroup`
over all buses), ``detector``, ``light`` and, when anything is simulated, the shared
``world``. Closing the bench makes it safe whatever happened: arms stopped, light off, the
axes that park on close parked (not after :meth:`Bench.abort`), the arms and the light read
back into :attr:`Bench.final_state` (:mod:`acquisition.run.safe_state`: what a stopped run's last
line says), then each device closed (servos torque off as configured). The bench also does
what measurements share: the light off for a dark (:meth:`Bench.light_off`), the white
reference on a simulated sample holder (:meth:`Bench.white_in_place`), a simulated camera's
scratch files removed (:meth:`Bench.discard_scratch`), and a fly scan's segment
(:meth:`Bench.fly`: the arms along a :class:`~drivers.fly.FlySegment` while the detector
streams buffered readings and the axes stream their positions).

One clock for a fly scan. The bench hands the same :class:`~drivers.clock.Clock` to every
device it opens (the simulated ones share the world's virtual clock), so the meter's
``BufferedReadings`` times and the bus's ``PositionSample.t_s`` (the middle of each Sync
Read's round trip; per axis ``times_s``) are on one time base. A reading's window ends at
``BufferedReadings.end_times_s()`` (``t0_s + t_s``: the driver's estimate of the first
window's end plus the instrument's own timestamps) and starts one ``integration_s`` earlier;
a meter that gives no ``t0_s`` has its windows start at ``host_time_s + t_s`` (the clock just
before the run started). The instrument timer's drift against the host clock over one segment
(ppm) is not corrected, and the remaining latency (``time_uncertainty_s``: a few ms) is far
below one integration window.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Mapping

from drivers.clock import SYSTEM_CLOCK, Clock
from drivers.errors import DeviceError
from drivers.rig import BusConfig, DeviceConfig, RigConfig

log = logging.getLogger(__name__)



class CombinedAxes:
    """Several axis groups (one per bus) behind one AxisGroup; buses move concurrently."""

    def __init__(self, groups: list):
        self.groups = groups
        self.axes = {name: ax for g in groups for name, ax in g.axes.items()}
        self._owner = {name: g for g in groups for name in g.axes}

    def _split(self, targets: Mapping[str, float]):
        per: dict[int, tuple[Any, dict[str, float]]] = {}
        for name, value in targets.items():
            if name not in self._owner:
                raise DeviceError("axes", f"no axis {name!r} (axes: {', '.join(self.axes)})")
            per.setdefault(id(self._owner[name]), (self._owner[name], {}))[1][name] = value
        return list(per.values())

    def check(self, targets_deg: Mapping[str, float]) -> None:
        for group, part in self._split(targets_deg):
            group.check(part)

    def move(self, targets_deg: Mapping[str, float], timeout_s: float) -> dict[str, float]:
        parts = self._split(targets_deg)
        for group, part in parts:  # every target checked before anything moves
            group.check(part)
        if len(parts) == 1:
            group, part = parts[0]
            return dict(group.move(part, timeout_s))
        with ThreadPoolExecutor(len(parts)) as pool:
            futures = [pool.submit(g.move, p, timeout_s) for g, p in parts]
            out = {}
            for f in futures:
                out.update(f.result())
        return out

    def positions_deg(self, timeout_s: float = 1.0) -> dict[str, float]:
        return {k: v for g in self.groups for k, v in g.positions_deg(timeout_s).items()}

    def start_move(self, targets_deg: Mapping[str, float], velocity_deg_s=None, acceleration_deg_s2=None):
        """Start each bus's part of the move (``start_move`` of every group concerned, each
        checked before any is sent) and return one record: targets, start positions and
        profiles merged, ``t_start_s`` the earliest start and ``predicted_s`` until the last
        axis should arrive. Velocities and accelerations: one value for all, or per axis."""
        from drivers.dynamixel.bus import StartedMove

        parts = self._split(targets_deg)
        for group, part in parts:
            group.check(part)

        def share(value, part):
            return {k: v for k, v in value.items() if k in part} if isinstance(value, Mapping) else value

        try:
            moves = [g.start_move(p, share(velocity_deg_s, p), share(acceleration_deg_s2, p)) for g, p in parts]
        except BaseException:
            self.stop()  # the parts already started must not run on alone
            raise
        t0 = min(m.t_start_s for m in moves)

        def merged(key: str) -> dict[str, float]:
            return {k: v for m in moves for k, v in getattr(m, key).items()}

        return StartedMove(targets_deg=merged("targets_deg"), start_deg=merged("start_deg"),
                           velocity_deg_s=merged("velocity_deg_s"), acceleration_deg_s2=merged("acceleration_deg_s2"),
                           t_start_s=t0, predicted_s=max(m.t_start_s + m.predicted_s for m in moves) - t0)

    def stream_positions(self, axes=None, **kwargs):
        """Every concerned bus streamed at once (a thread each), merged: yields each bus's
        samples (positions of that bus's axes only) once all streams have ended, in time
        order. Arguments as :meth:`drivers.dynamixel.DynamixelBus.stream_positions`."""
        names = list(axes) if axes is not None else list(self.axes)
        parts = [(g, list(p)) for g, p in self._split({n: 0.0 for n in names})]
        with ThreadPoolExecutor(len(parts)) as pool:
            futures = [pool.submit(lambda g=g, p=p: list(g.stream_positions(p, **kwargs))) for g, p in parts]
            samples = [s for f in futures for s in f.result()]
        yield from sorted(samples, key=lambda s: s[0])

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop every group, each tried even if another fails; then the first error raised."""
        errors = []
        for g in self.groups:
            try:
                g.stop(timeout_s)
            except Exception as exc:  # the other buses must be stopped all the same
                errors.append(exc)
        if errors:
            raise errors[0]

    def abort(self) -> None:
        """Abort every group that can (``abort()``: a flag each bus's waits act on, stopping
        its axes where they are, in whichever thread moves them)."""
        for g in self.groups:
            abort = getattr(g, "abort", None)
            if abort is not None:
                abort()

    def park(self, timeout_s: float) -> dict[str, float]:
        return {k: v for g in self.groups for k, v in g.park(timeout_s).items()}

    def close(self) -> None:
        for g in self.groups:
            g.close()


class Bench:
    """The open devices of a rig; a context manager that leaves the hardware safe."""

    def __init__(self, rig: RigConfig, axes, detector, light, world, stack: ExitStack, clock: Clock = SYSTEM_CLOCK):
        self.rig, self.axes, self.detector, self.light, self.world = rig, axes, detector, light, world
        self.clock = clock
        self._stack = stack
        #: abort() was called: the arms stay where they were stopped (nothing parks them).
        self.aborted = False
        #: What close() read back (acquisition.run.safe_state.SafeState); None until closed.
        self.final_state = None
        self._light_off_error = ""  # why the last light.off() failed, for the final state

    @contextmanager
    def light_off(self, timeout_s: float = 10.0):
        """The light off for the ``with`` block, and back on after it if it was on. An
        always-on lamp raises :class:`~drivers.errors.DeviceError` on entering."""
        was_on = self.light.is_on()
        self.light.off()
        try:
            yield
        finally:
            if was_on:
                self.light.on(timeout_s)

    @contextmanager
    def white_in_place(self, reflectance: float, ordinal: int = 0):
        """On a simulated bench, a white Lambertian of ``reflectance`` on the sample holder for
        the ``with`` block (each ``ordinal`` its own noise); a real bench is left alone."""
        if self.world is None:
            yield
            return
        with self.world.reference_in_place(reflectance, ordinal):
            yield

    def discard_scratch(self, *paths) -> None:
        """Remove the files among ``paths`` that a simulated camera wrote into its temporary
        folder: scratch, once copied or decoded. Other files are kept."""
        if self.world is None:
            return
        from simulator.bench import SCRATCH_PREFIX

        for path in paths:
            path = Path(path)
            if path.parent.name.startswith(SCRATCH_PREFIX):
                path.unlink(missing_ok=True)

    def check_fly(self, segment: Any) -> None:
        """Refuse a fly segment before anything moves (:func:`acquisition.scans.flyer.check_segment`)."""
        from acquisition.scans.flyer import check_segment

        check_segment(self.rig, segment)

    def flyer(self) -> Any:
        """The fly scan's device on this bench: :class:`acquisition.scans.flyer.SegmentFlyer`
        (prepare / kickoff / complete / stop)."""
        from acquisition.scans.flyer import SegmentFlyer

        return SegmentFlyer(self)

    def fly(self, segment: Any, count: int, interval_s: float, timeout_s: float, *,
            integration_s: float | None = None, stream_interval_s: float | None = None) -> Any:
        """Run ``segment`` (the arms at its start) while the detector takes ``count`` buffered
        readings ``interval_s`` apart: the flyer's lifecycle at once (:meth:`flyer`), its
        :class:`~acquisition.scans.flyer.FlyCapture` returned."""
        flyer = self.flyer()
        flyer.prepare(segment, count, interval_s, timeout_s, integration_s=integration_s,
                      stream_interval_s=stream_interval_s)
        flyer.kickoff()
        return flyer.complete()

    def abort(self) -> None:
        """Abort the arms' motion (a second Ctrl-C): axes that can be aborted (a Dynamixel
        bus: :meth:`drivers.dynamixel.DynamixelBus.abort`) stop where they are within a
        fraction of a second of any wait, in whichever thread moves them, and take no further
        goal; closing the bench then parks nothing. Only sets flags: safe from a signal
        handler (the stop itself is sent by the waits, and by :meth:`safe_stop`)."""
        self.aborted = True
        abort = getattr(self.axes, "abort", None) if self.axes is not None else None
        if abort is not None:
            abort()

    def safe_stop(self) -> None:
        """Stop the arms and switch the light off; log (never raise) what fails, so that
        every safety action is tried."""
        try:
            if self.axes is not None:
                self.axes.stop()
        except Exception as exc:
            log.error("could not stop the arms: %s", exc)
        if self.light is not None:
            try:
                self.light.off()
                self._light_off_error = ""
            except DeviceError as exc:  # e.g. an always-on lamp cannot be switched off
                self._light_off_error = str(exc)
                log.info("%s", exc)
            except Exception as exc:
                self._light_off_error = str(exc)
                log.error("could not switch the light off: %s", exc)

    def close(self):
        """Make the bench safe, read it back, close every device; returns what was read back.

        The arms stop and the light goes off (:meth:`safe_stop`); the axes configured to park
        on close are parked here, through the collision guard if there is one, unless the
        bench was aborted; then the arms' positions (and torque) and the light's state are
        read back into :attr:`final_state` (:func:`acquisition.run.safe_state.read_safe_state`)
        before every device is closed (each closes even if another fails). A second call
        returns the first's reading."""
        if self.final_state is not None:
            return self.final_state
        from acquisition.run.safe_state import read_safe_state

        self.safe_stop()
        parked = {n: a.park_deg for n, a in self.rig.axes.items() if a.on_close == "park"}
        if parked and self.axes is not None and not self.aborted:
            try:  # here rather than in the drivers' close: through the guard, and before the reading
                self.axes.move(parked, 300.0)
            except Exception as exc:
                log.error("could not park the arms on close: %s", exc)
        self.final_state = read_safe_state(self.rig, self.axes, self.light, self._light_off_error)
        self._stack.close()  # every device is closed even if one of them fails
        return self.final_state

    def __enter__(self) -> "Bench":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc is None:
            self.close()
            return
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C that no run took (gonio move, park):
            self.abort()  # the arms stop where they are; closing parks nothing
        try:
            self.close()
        except Exception as close_error:  # the error that ended the run is the one to report
            log.error("while closing the bench after %s: %s", exc, close_error)
        if self.final_state is not None:  # read back before the devices closed, even if one failed to
            exc.safe_state = self.final_state  # what the error's last line can say was read back (gonio run)


def open_bench(rig: RigConfig, *, simulate: bool = False, clock: Clock | None = None, axes: bool = True,
               detector: bool = True, light: bool = True) -> Bench:
    """Open the rig's devices. ``simulate`` replaces every driver by its simulated twin;
    ``axes=False`` leaves the servos alone (``bench.axes`` is then None), ``detector=False``
    and ``light=False`` the meter (or camera) and the light (``bench.detector``,
    ``bench.light`` None): the arms move with the meter or the shutter off or unplugged.

    In three steps, so that a bench that cannot be opened changes nothing on any device:
    every serial port is held first (:mod:`drivers.ownership`: a port another process holds
    is refused, naming that process, before anything is sent on any port); then every device
    is opened, sending nothing; then they are configured, the detector before the servos
    (whose torque is what matters most). A failure on the way releases what was opened —
    ports closed, devices left as they are: no torque off, no shutter moved — and lets go of
    the ports; from then on closing the bench makes every device safe.
    """
    buses = list(rig.buses.values()) if axes else []
    sim_buses = [b for b in buses if simulate or b.driver == "simulated"]
    real_buses = [b for b in buses if b not in sim_buses]
    det_config = rig.detector if detector else None  # the detector and the light to open (None: not these)
    light_config = rig.light if light else None
    det_sim = det_config is not None and (simulate or det_config.driver.startswith("simulated"))
    light_sim = light_config is not None and (simulate or light_config.driver == "simulated")
    world = sim_axes = sim_det = sim_light = None
    if sim_buses or det_sim or light_sim:
        from simulator.bench import simulated_devices
        from simulator.clock import VirtualClock

        world, sim_axes, sim_det, sim_light = simulated_devices(rig, clock if isinstance(clock, VirtualClock) else None)
        if clock is None:
            clock = world.clock
    clock = clock or SYSTEM_CLOCK
    stack = ExitStack()
    opened: list = []  # real devices opened, not yet the bench's: released as they are if opening fails
    try:
        from drivers.ownership import hold_port

        for device, port in _serial_ports(rig, real_buses, None if det_sim else det_config,
                                          None if light_sim else light_config):
            stack.enter_context(hold_port(port, device))
        groups: list = []
        if sim_buses:
            assert sim_axes is not None  # simulated_devices made it, above
            groups.append(stack.enter_context(sim_axes))
        for bus in real_buses:
            from drivers.dynamixel import DynamixelBus

            on_bus = [a for a in rig.axes.values() if a.bus == bus.name]
            opened.append(DynamixelBus(_bus_port(rig, bus), bus.baudrate, on_bus, clock=clock, configure=False))
        unconfigured = list(opened)
        groups += unconfigured
        the_detector = the_light = None
        if det_config is not None:
            if det_sim:
                assert sim_det is not None  # simulated_devices made it, above
                the_detector = stack.enter_context(sim_det)
            else:
                the_detector = _open_detector(det_config, clock, stack, opened)
        if light_config is not None:
            if light_sim:
                assert sim_light is not None  # simulated_devices made it, above
                the_light = stack.enter_context(sim_light)
            else:
                the_light = _open_light(light_config, clock, opened)
        # Every port is open and nothing was sent: now the devices change state, the servos last.
        if det_config is not None and not det_sim:
            _configure_detector(det_config, the_detector)
        for bus in unconfigured:
            bus.configure()
        group = None if not groups else groups[0] if len(groups) == 1 else CombinedAxes(groups)
        if group is not None and rig.geometry.collisions:
            from drivers.guard import CollisionGuard

            group = CollisionGuard(group, rig)
    except BaseException:
        for device in reversed(opened):
            device.release()
        stack.close()
        raise
    for device in opened:  # the bench's now: closing it makes them safe
        stack.enter_context(device)
    return Bench(rig, group, the_detector, the_light, world, stack, clock)


def _serial_ports(rig: RigConfig, buses, detector: DeviceConfig | None, light: DeviceConfig | None):
    """(device label, port) of every serial port the bench opens: the real buses, a line
    meter's, a serial shutter's (cameras have none). ``detector``, ``light``: the real ones
    opened (None: none)."""
    for bus in buses:
        yield f"dynamixel bus {bus.port}", _bus_port(rig, bus)
    if detector is not None and detector.driver in ("keithley6485", "newport1830c"):
        yield f"{detector.driver} detector ({detector.options['port']})", detector.options["port"]
    if light is not None and light.driver == "serial-shutter":
        from drivers.light import SerialShutter

        port = light.options["port"]
        yield SerialShutter.label("light", port), port


def _bus_port(rig: RigConfig, bus: BusConfig) -> str:
    """A real bus's serial port (the rig reader requires one; a RigConfig made in code may lack it)."""
    if bus.port is None:
        raise ValueError(f"{rig.path}: [bus.{bus.name}]: a {bus.driver} bus needs a port")
    return bus.port


def _open_detector(det: DeviceConfig, clock: Clock, stack: ExitStack, opened: list):
    """The detector, opened: a line meter sends nothing yet (:func:`_configure_detector`) and
    joins ``opened``; a camera is opened into ``stack``."""
    o = det.options
    if det.driver == "keithley6485":
        from drivers.keithley6485 import Keithley6485

        opened.append(Keithley6485(o["port"], o["baudrate"], o["timeout_s"], clock=clock, name="detector",
                                   line_frequency_hz=o.get("line_frequency_hz", 50)))
        return opened[-1]
    if det.driver == "newport1830c":
        from drivers.newport1830c import SAMPLE_PERIOD_S, Newport1830C

        opened.append(Newport1830C(o["port"], o["baudrate"], o["timeout_s"], clock=clock, name="detector",
                                   sample_period_s=o.get("sample_period_s", SAMPLE_PERIOD_S)))
        return opened[-1]
    from drivers.cameras import open_camera

    if det.driver == "opencv":
        return stack.enter_context(open_camera("opencv", index_or_path=o["device"], backend=o["backend"],
                                               width=o["width"], height=o["height"], clock=clock))
    if o["mode"] == "gphoto2":
        return stack.enter_context(open_camera("gphoto2", destination=o["destination"], clock=clock))
    return stack.enter_context(open_camera("raw_folder", folder=o["folder"], destination=o["destination"], clock=clock))


def _configure_detector(det: DeviceConfig, meter) -> None:
    """A line meter set up as the rig says (a camera needs nothing)."""
    o = det.options
    if det.driver == "keithley6485":
        if o["zero_correct"]:
            meter.zero_correct()  # ends with zero check off
        else:
            meter.set_zero_check(False)  # the 6485 powers up with its input shunted
        meter.set_range(o["range"])
        meter.set_nplc(o["nplc"])
    elif det.driver == "newport1830c" and o["wavelength_nm"] is not None:
        meter.set_wavelength(o["wavelength_nm"])


def _open_light(light: DeviceConfig, clock: Clock, opened: list):
    from drivers.light import AlwaysOnLight, SerialShutter

    if light.driver == "always-on":
        return AlwaysOnLight("light")  # nothing to open or close
    o = light.options
    opened.append(SerialShutter(o["port"], o["baudrate"], o["timeout_s"], clock=clock, settle_s=o["settle_s"],
                                name="light"))
    return opened[-1]
