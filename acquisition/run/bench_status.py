"""A look at a rig's meter and light that changes nothing (``gonio status --rig``).

Opening the bench sets the meter up (zero correction, range, integration) and closing it
makes the devices safe (the shutter closed, the meter's input shunted): right for a run,
wrong for a look. Here a line meter or a serial shutter is opened on its own port, asked only
queries (identity, zero check, state, one reading where taking it needs no setting changed)
and released as it was (:meth:`drivers.line_instrument.LineInstrument.release`). Its port is
held meanwhile (:mod:`drivers.ownership`), so a port a run holds is reported as that run's.
Cameras and simulated devices have no such state: they are opened as a run opens them.
"""

from __future__ import annotations

from drivers.rig import CAMERA_DRIVERS, RigConfig

#: Wall-clock seconds for the identity query and for one reading.
IDENTIFY_S, READ_S = 5.0, 10.0


def describe_detector(rig: RigConfig) -> str:
    """One line on the rig's detector, e.g. ``"KEITHLEY ...,MODEL 6485,...; one reading 1.2e-09 A"``.

    Raises
    ------
    drivers.errors.DeviceError
        It cannot be opened (absent, unplugged, held by another process) or does not answer.
    ValueError
        The rig has no detector.
    """
    det = rig.detector
    if det is None:
        raise ValueError(f"{rig.path}: the rig has no [detector]")
    o = det.options
    if det.driver == "keithley6485":
        from drivers.keithley6485 import Keithley6485

        meter = Keithley6485(o["port"], o["baudrate"], o["timeout_s"], name="detector",
                             line_frequency_hz=o.get("line_frequency_hz", 50))
        try:
            ident = meter.identify(IDENTIFY_S)
            if meter.query("SYST:ZCH?", IDENTIFY_S).strip() == "1":
                return f"{ident}; zero check on (input shunted): no reading until a run or gonio read sets it up"
            reading = meter.read(READ_S)
            return f"{ident}; one reading {reading.value:.6g} {reading.unit}"
        finally:
            meter.release()
    if det.driver == "newport1830c":
        from drivers.newport1830c import SAMPLE_PERIOD_S, Newport1830C

        newport = Newport1830C(o["port"], o["baudrate"], o["timeout_s"], name="detector",
                               sample_period_s=o.get("sample_period_s", SAMPLE_PERIOD_S))
        try:  # a reading first clears its status and selects watts: gonio read does that
            return newport.identify(IDENTIFY_S)
        finally:
            newport.release()
    from acquisition.run.bench import open_bench

    with open_bench(rig, axes=False, light=False) as bench:  # a camera or a simulated meter
        if det.driver in CAMERA_DRIVERS:
            return f"camera {bench.detector.name} opened"
        reading = bench.detector.read(READ_S)
        return f"{bench.detector.identify(IDENTIFY_S)}; one reading {reading.value:.6g} {reading.unit}"


def describe_light(rig: RigConfig) -> str:
    """``"on"`` or ``"off"`` (a serial shutter's state as it reports it), ``"always on"``, or
    the simulated light's; raises :class:`~drivers.errors.DeviceError` as :func:`describe_detector`,
    ValueError if the rig has no light."""
    light = rig.light
    if light is None:
        raise ValueError(f"{rig.path}: the rig has no [light]")
    if light.driver == "always-on":
        return "always on (no shutter)"
    if light.driver == "serial-shutter":
        from drivers.light import SerialShutter

        o = light.options
        shutter = SerialShutter(o["port"], o["baudrate"], o["timeout_s"], settle_s=o["settle_s"], name="light")
        try:
            return "on" if shutter.is_on() else "off"
        finally:
            shutter.release()
    from acquisition.run.bench import open_bench

    with open_bench(rig, axes=False, detector=False) as bench:
        return "on" if bench.light.is_on() else "off"
