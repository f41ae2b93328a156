"""The rig file: which servos, meter, camera and light a bench has, and where they are.

```toml
[rig]
name = "bench-1"
kinematics = "two-arm"          # or "rotating-sample"

[bus.main]
port = "/dev/ttyUSB0"
baudrate = 57600

[axes.light_azimuth]            # light_azimuth, light_zenith, detector_azimuth, detector_zenith
bus = "main"                    # (rotating-sample: sample_rotation instead of light_azimuth)
id = 1
model = "XM430-W350"
min_deg = -170.0
max_deg = 170.0
max_velocity_deg_s = 60.0
max_acceleration_deg_s2 = 120.0
# optional: gear_ratio = 1.0, zero_offset_deg = 0.0, tolerance_deg = 0.2, park_deg = 0.0,
#           on_close = "torque-off" | "park"

[axes.sample_changer]           # optional: a sample changer, the white standard beside the sample
bus = "main"                    # (an axis like the others; the campaign's reference.white_mode =
id = 5                          #  "changer" moves it to white_deg for each white reference)
model = "XL430-W250"
min_deg = 0.0
max_deg = 180.0
max_velocity_deg_s = 90.0
max_acceleration_deg_s2 = 180.0

[changer]                       # required with [axes.sample_changer], and only with it
sample_deg = 0.0                # the sample in the beam (inside the axis's limits)
white_deg = 90.0                # the white standard in the beam (apart from sample_deg by more
                                # than twice the axis's tolerance)
white_reflectance = 0.99        # the standard's reflectance, for simulated and emulated benches

[detector]
driver = "keithley6485"         # newport1830c | opencv | raw-tether
port = "/dev/ttyUSB1"
baudrate = 9600                 # keithley6485: 300 ... 57600 (its front panel's); newport1830c: 9600
# keithley6485: range = "auto", nplc = 1.0 (0.01 ... 50 at 50 Hz, 60 at 60 Hz), zero_correct = false,
#   line_frequency_hz = 50 (or 60: the mains; a campaign's exposure sets NPLC = exposure × line_frequency_hz)
# newport1830c: wavelength_nm, sample_period_s = 0.04 (seconds between the meter's samples,
#   in (0, 1]; a campaign's exposure picks the averaging filter of 1, 4 or 16 samples whose
#   window, samples × sample_period_s, is the longest that fits in it)

[light]
driver = "always-on"            # serial-shutter
```

Loaded into frozen dataclasses, validated on load: every error names the file, the key and
what was expected; unknown keys are errors, said before any other (with the key they most
resemble); every bus and device has a serial port of its own; ``[geometry]`` lengths are in
metres, at most 10 m (a distance) and 0.5 m (the aperture), so millimetres are caught. Nothing
here opens a port: that is :func:`acquisition.run.bench.open_bench`'s job.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from typing import Any, Mapping

from .axis_config import AxisConfig, AxisConfigError
from .config import REQUIRED, ConfigError, Table, did_you_mean, load_toml
from .detector_timing import SIMULATED_CAMERA_READOUT_S
from .dynamixel.control_table import MODELS as SERVO_MODELS
from .rig_geometry import KINEMATICS_JOINTS as KINEMATICS_AXES
from .rig_geometry import CollisionRule, Geometry

AXIS_NAMES = ("light_azimuth", "light_zenith", "detector_azimuth", "detector_zenith", "sample_rotation",
              "sample_changer")
#: The sample changer's axis: not a joint of the kinematics; its positions are in ``[changer]``.
CHANGER_AXIS = "sample_changer"

#: Baud rates a Dynamixel X-series servo can be set to (its Baud Rate register's values).
DYNAMIXEL_BAUDRATES = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000, 4500000)
#: Baud rates of a serial shutter (the meters state their own: keithley6485.BAUDRATES, newport1830c.BAUDRATES).
SERIAL_BAUDRATES = (300, 600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)

# Per driver: option -> (TOML type, default or REQUIRED). The option names are the drivers'
# keyword arguments, so the rig file documents the drivers and vice versa. Every detector
# also takes ``dark_corrected = true``: it subtracts its own dark signal, so campaigns skip
# their dark references.
_SERIAL = {"port": (str, REQUIRED), "baudrate": (int, 9600), "timeout_s": (float, 1.0)}
DETECTOR_DRIVERS: dict[str, dict[str, tuple[type, Any]]] = {
    # line_frequency_hz: the mains (50 or 60 Hz); a campaign's exposure sets NPLC = exposure × it
    "keithley6485": {**_SERIAL, "range": (object, "auto"), "nplc": (float, 1.0), "zero_correct": (bool, False),
                     "line_frequency_hz": (int, 50)},
    # sample_period_s: seconds between the meter's samples, which its filters average (1, 4 or
    # 16 of them); a campaign's exposure picks the filter whose window fits (0.04 s: 0.04 ... 0.64 s)
    "newport1830c": {**_SERIAL, "wavelength_nm": (int, None), "sample_period_s": (float, 0.04)},
    "opencv": {"device": (object, REQUIRED), "backend": (str, "v4l2"), "width": (int, None), "height": (int, None)},
    "raw-tether": {"mode": (str, "folder"), "folder": (str, None), "destination": (str, None)},
    # the simulated camera on the detector arm (simulator.camera.SimulatedCamera), writing DNG raws
    "simulated-camera": {"width": (int, 320), "height": (int, 240), "focal_px": (float, 1200.0),
                         "sample_size_m": (float, 0.05), "readout_s": (float, SIMULATED_CAMERA_READOUT_S)},
    # the simulated photocell (simulator.photocell.PhotocellModel); defaults there
    "simulated": {"responsivity_a_per_w": (float, None), "view_area_m2": (float, None), "dark_current_a": (float, None),
                  "read_noise_a": (float, None), "integration_s": (float, None), "readout_s": (float, None),
                  "range": (object, "auto")},
}
for _options in DETECTOR_DRIVERS.values():
    _options["dark_corrected"] = (bool, False)

LIGHT_DRIVERS: dict[str, dict[str, tuple[type, Any]]] = {
    "always-on": {},
    "serial-shutter": {**_SERIAL, "settle_s": (float, 0.0)},
    # the simulated lamp (simulator.devices.LampModel); defaults there
    "simulated": {"intensity_w_sr": (float, None), "drift_per_hour": (float, None), "warmup_deficit": (float, None),
                  "warmup_tau_s": (float, None), "switchable": (bool, True)},
}
#: The longest distance from the sample [m] a rig file's [geometry] may give: no goniometer
#: arm is 10 m long, so a larger value is in other units (millimetres: 600 for 0.6 m).
MAX_DISTANCE_M = 10.0
#: The widest detector aperture [m] a rig file may give (half a metre: millimetres, surely).
MAX_APERTURE_M = 0.5

#: The longest Newport 1830-C sample period [s] a rig file may give: the meter samples some
#: 25 times a second, so a period of more than a second is a mistake (milliseconds?).
NEWPORT_SAMPLE_PERIOD_MAX_S = 1.0
BUS_DRIVERS = ("dynamixel", "simulated")

#: Every key a rig file's tables may have: a key outside these is refused as unknown, naming
#: the table and the key it most resembles, before any value is checked. ``[bus]`` and
#: ``[axes]`` hold one table per bus and per axis; ``[sample]`` is checked by the simulator.
KEYS = {
    "": ("rig", "bus", "axes", "changer", "detector", "light", "geometry", "sample"),
    "rig": ("name", "kinematics", "settle_s"),
    "bus": ("driver", "port", "baudrate"),
    "axis": tuple(f.name for f in fields(AxisConfig) if f.name != "name"),
    "changer": ("sample_deg", "white_deg", "white_reflectance"),
    "geometry": ("light_distance_m", "detector_distance_m", "detector_aperture_m", "min_separation_deg",
                 "max_zenith_deg", "collision"),
    # a device table: its driver and the options of every driver (those of another driver
    # than the one named are refused once the driver is known)
    "detector": ("driver", *sorted({k for o in DETECTOR_DRIVERS.values() for k in o})),
    "light": ("driver", *sorted({k for o in LIGHT_DRIVERS.values() for k in o})),
}
#: Detector drivers that take images (captures are files), not readings.
CAMERA_DRIVERS = ("opencv", "raw-tether", "simulated-camera")


@dataclass(frozen=True)
class BusConfig:
    """A serial bus of servos (``[bus.NAME]``)."""

    name: str
    port: str | None
    baudrate: int = 57600
    driver: str = "dynamixel"


@dataclass(frozen=True)
class DeviceConfig:
    """The detector or the light: a driver name and that driver's options."""

    driver: str
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ChangerConfig:
    """A sample changer (``[changer]``): the ``sample_changer`` axis's two positions [deg]."""

    sample_deg: float
    white_deg: float
    white_reflectance: float = 0.99
    axis: str = CHANGER_AXIS


@dataclass(frozen=True)
class RigConfig:
    """A whole bench, as read from a rig file."""

    name: str
    kinematics: str
    buses: Mapping[str, BusConfig]
    axes: Mapping[str, AxisConfig]
    detector: DeviceConfig | None = None
    light: DeviceConfig | None = None
    geometry: Geometry = field(default_factory=Geometry)
    settle_s: float = 0.0
    #: The raw ``[sample]`` table (validated by the simulator, which knows the models).
    sample: Mapping[str, Any] | None = None
    path: str = "<rig>"
    changer: ChangerConfig | None = None

    @property
    def limits(self) -> dict[str, tuple[float, float]]:
        """Soft limits {joint: (min_deg, max_deg)}."""
        return {n: (a.min_deg, a.max_deg) for n, a in self.axes.items()}

    def serial_ports(self) -> dict[str, str]:
        """Every serial port the rig names: ``{"bus.main": port, "detector": port, ...}``."""
        # A dynamixel bus's port is required by the rig file; a simulated bus's is not a port.
        ports = {f"bus.{b.name}": b.port for b in self.buses.values() if b.driver != "simulated" and b.port is not None}
        for role, dev in (("detector", self.detector), ("light", self.light)):
            if dev is not None and "port" in dev.options:
                ports[role] = dev.options["port"]
        return ports

    def with_ports(self, ports: Mapping[str, str]) -> "RigConfig":
        """A copy with ports replaced (keys as in :meth:`serial_ports`)."""
        buses = {n: replace(b, port=ports.get(f"bus.{n}", b.port)) for n, b in self.buses.items()}
        devices = {}
        for role in ("detector", "light"):
            dev = getattr(self, role)
            if dev is not None and role in ports:
                dev = replace(dev, options={**dev.options, "port": ports[role]})
            devices[role] = dev
        return replace(self, buses=buses, **devices)


def _low_high_check(v: Any) -> str | None:
    """None for a [low_deg, high_deg] pair of numbers with low <= high, else what was expected."""
    ok = len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) and v[0] <= v[1]
    return None if ok else "expected [low_deg, high_deg]"


def load_rig(path: str | Path) -> RigConfig:
    """Read and validate a rig file; raises :class:`~drivers.config.ConfigError`."""
    return parse_rig(load_toml(path), path)


def parse_rig(data: Mapping[str, Any], path: str | Path = "<rig>") -> RigConfig:
    doc = Table(data, path, keys=KEYS[""])
    rig = doc.table("rig", keys=KEYS["rig"])
    name = rig.get("name", str)
    kinematics = rig.get("kinematics", str, "two-arm", choices=tuple(KINEMATICS_AXES))
    settle_s = rig.get("settle_s", float, 0.0, check=lambda v: None if v >= 0 else "must be >= 0")
    rig.finish()

    buses = {}
    bus_tables = doc.table("bus")
    for bus_name in bus_tables.data:
        t = bus_tables.table(bus_name, keys=KEYS["bus"])
        driver = t.get("driver", str, "dynamixel", choices=BUS_DRIVERS)
        port = t.get("port", str) if driver == "dynamixel" else t.get("port", str, None)
        buses[bus_name] = BusConfig(bus_name, port, t.get("baudrate", int, 57600, choices=DYNAMIXEL_BAUDRATES), driver)
        t.finish()

    axes: dict[str, AxisConfig] = {}
    axes_table = doc.table("axes")
    for axis_name in axes_table.data:
        if axis_name not in AXIS_NAMES:
            raise axes_table.error(axis_name, f"unknown axis{did_you_mean(axis_name, AXIS_NAMES)} "
                                              f"(expected one of {', '.join(AXIS_NAMES)})")
        t = axes_table.table(axis_name, keys=KEYS["axis"])
        if not isinstance(t.data.get("bus", ""), str) or not isinstance(t.data.get("model", ""), str):
            raise t.error("bus" if not isinstance(t.data.get("bus", ""), str) else "model", "expected a string")
        try:
            cfg = AxisConfig.from_table(axis_name, t.data)
        except AxisConfigError as exc:
            message = str(exc).removeprefix(f"axis {exc.axis!r}: {exc.field} ")
            raise ConfigError(path, f"axes.{axis_name}.{exc.field}", message) from None
        except TypeError as exc:  # a value of the wrong type that the dataclass could not take
            raise ConfigError(path, f"axes.{axis_name}", str(exc)) from None
        if cfg.bus not in buses:
            raise t.error("bus", f"names no [bus.{cfg.bus}] table (buses: {', '.join(buses) or 'none'})")
        if cfg.model not in SERVO_MODELS:
            raise t.error("model", f"{cfg.model!r} is not a servo model the drivers know "
                                   f"(known: {', '.join(SERVO_MODELS)})")
        axes[axis_name] = cfg
    needed = KINEMATICS_AXES[kinematics]
    missing = [a for a in needed if a not in axes]
    if missing:
        raise ConfigError(path, "axes", f"kinematics {kinematics!r} needs [axes.{missing[0]}] "
                                        f"(needs {', '.join(needed)})")
    extra = [a for a in axes if a not in needed and a != CHANGER_AXIS]
    if extra:
        raise ConfigError(path, f"axes.{extra[0]}", f"is not a joint of kinematics {kinematics!r} "
                                                    f"(joints: {', '.join(needed)})")
    ids: dict[tuple[str, int], str] = {}
    for cfg in axes.values():
        other = ids.setdefault((cfg.bus, cfg.id), cfg.name)
        if other != cfg.name:
            raise ConfigError(path, f"axes.{cfg.name}.id",
                              f"{cfg.id} is already used by axes.{other} on bus {cfg.bus!r}")

    changer = _changer(doc, axes)
    detector = _device(doc, "detector", DETECTOR_DRIVERS)
    light = _device(doc, "light", LIGHT_DRIVERS)
    geometry = _geometry(doc, needed)
    parked = {n: a.park_deg for n, a in axes.items()}
    for rule in geometry.collisions:  # the arms rest at park: it must not be inside a forbidden box
        if bool(rule.hits({k: float(v) for k, v in parked.items()})):
            raise ConfigError(path, "geometry.collision", f"rule {rule.name!r} contains the park position "
                              f"{', '.join(f'{k} = {v:g}' for k, v in parked.items())} deg")
    sample = doc.table("sample", None)
    sample = dict(sample.data) if sample is not None else None
    doc.finish()
    config = RigConfig(name, kinematics, buses, axes, detector, light, geometry, settle_s, sample, str(path), changer)
    _check_ports_apart(config)
    return config


def _check_ports_apart(rig: RigConfig) -> None:
    """Every serial port belongs to one device: two buses, or a bus and a meter, on one port
    would talk over each other (and the second open of the port fails on the bench)."""
    owner: dict[str, str] = {}
    for role, port in rig.serial_ports().items():
        if port in owner:
            raise ConfigError(rig.path, f"{role}.port", f"{port!r} is already the port of [{owner[port]}]: every bus "
                                                        "and device needs a serial port of its own")
        owner[port] = role


def _changer(doc: Table, axes: Mapping[str, AxisConfig]) -> ChangerConfig | None:
    t = doc.table("changer", None, keys=KEYS["changer"])
    axis = axes.get(CHANGER_AXIS)
    if t is None:
        if axis is not None:
            raise ConfigError(doc.path, f"axes.{CHANGER_AXIS}", "needs a [changer] table with sample_deg and white_deg")
        return None
    if axis is None:
        raise ConfigError(doc.path, "changer", f"needs an [axes.{CHANGER_AXIS}] to move the changer")

    def inside(v: float) -> str | None:
        return None if axis.min_deg <= v <= axis.max_deg else \
            f"must lie inside the limits of axes.{CHANGER_AXIS} [{axis.min_deg:g}, {axis.max_deg:g}] deg"

    sample_deg = t.get("sample_deg", float, check=inside)
    white_deg = t.get("white_deg", float, check=inside)
    if abs(white_deg - sample_deg) <= 2 * axis.tolerance_deg:
        raise t.error("white_deg", f"{white_deg:g} deg is not apart from sample_deg {sample_deg:g} deg "
                                   f"(needs more than twice the axis's tolerance, {2 * axis.tolerance_deg:g} deg)")
    rho = t.get("white_reflectance", float, 0.99, check=lambda v: None if 0 < v <= 1 else "must lie in (0, 1]")
    t.finish()
    return ChangerConfig(sample_deg, white_deg, rho)


def _geometry(doc: Table, joints: tuple[str, ...]) -> Geometry:
    t = doc.table("geometry", None, keys=KEYS["geometry"])
    if t is None:
        return Geometry()
    d = Geometry()
    g = {}
    for key, most in (("light_distance_m", MAX_DISTANCE_M), ("detector_distance_m", MAX_DISTANCE_M),
                      ("detector_aperture_m", MAX_APERTURE_M)):
        g[key] = t.get(key, float, getattr(d, key), check=partial(_metres, most=most))
    g["min_separation_deg"] = t.get("min_separation_deg", float, d.min_separation_deg,
                                    check=lambda v: None if 0 <= v < 180 else "must lie in [0, 180)")
    g["max_zenith_deg"] = t.get("max_zenith_deg", float, d.max_zenith_deg,
                                check=lambda v: None if 0 < v <= 90 else "must lie in (0, 90]")
    rules = []
    raw = t.get("collision", list, [])
    for i, entry in enumerate(raw):
        r = Table(entry, t.path, f"{t.key('collision')}[{i}]")
        name = r.get("name", str, f"collision-{i + 1}")
        ranges = {}
        for joint in list(r.data):
            if joint == "name":
                continue
            two_arm = "light_azimuth" in joints
            if joint not in joints and not (joint == "delta_azimuth" and two_arm):
                also = ", or delta_azimuth" if two_arm else "; delta_azimuth needs the two-arm kinematics"
                named = (*joints, "delta_azimuth") if two_arm else joints
                raise r.error(joint, f"is not a joint of this rig{did_you_mean(joint, named)} (joints: "
                                     f"{', '.join(joints)}{also})")
            value = r.get(joint, list, check=_low_high_check)
            ranges[joint] = (float(value[0]), float(value[1]))
        if not ranges:
            raise r.error("", "needs at least one joint range, e.g. light_zenith = [70, 90]")
        r.finish()
        rules.append(CollisionRule(name, ranges))
    t.finish()
    if g["detector_aperture_m"] >= g["detector_distance_m"]:
        raise t.error("detector_aperture_m", f"{g['detector_aperture_m']:g} m is not smaller than detector_distance_m "
                                             f"{g['detector_distance_m']:g} m: an aperture that wide is not a detector "
                                             "seeing one direction (diameter and distance in metres?)")
    return Geometry(**g, collisions=tuple(rules))


def _metres(value: float, most: float) -> str | None:
    """Why ``value`` is not a plausible length in metres (at most ``most``), or None."""
    if not value > 0:
        return "must be > 0 (metres)"
    if value > most:
        mm = f": the value is in metres, {value:g} mm would be {value / 1000:g}" if value / 1000 <= most else ""
        return f"must be at most {most:g} m on a bench{mm}"
    return None


def _device(doc: Table, role: str, drivers: Mapping[str, Mapping[str, tuple[type, Any]]]) -> DeviceConfig | None:
    t = doc.table(role, None, keys=KEYS[role])
    if t is None:
        return None
    driver = t.get("driver", str, choices=tuple(drivers))
    options = {}
    for key, (kind, default) in drivers[driver].items():
        if kind is object:
            value = t.take_raw(key) if t.has(key) else default
            if value is REQUIRED:
                raise t.error(key, "is required")
        else:
            value = t.get(key, kind, default)
        options[key] = value
    baudrates = _baudrates(driver)
    if "baudrate" in options and options["baudrate"] not in baudrates:
        raise t.error("baudrate", f"expected one of {', '.join(map(str, baudrates))} (what {driver} supports); "
                                  f"got {options['baudrate']!r}")
    if "timeout_s" in options and options["timeout_s"] <= 0:
        raise t.error("timeout_s", f"must be > 0; got {options['timeout_s']!r}")
    if driver in ("keithley6485", "simulated") and "range" in options:
        rng = options["range"]
        if not (rng == "auto" or (isinstance(rng, (int, float)) and not isinstance(rng, bool) and rng > 0)):
            raise t.error("range", f'expected "auto" or a current range in A (e.g. 2e-9); got {rng!r}')
    if driver == "newport1830c" and not 0 < options["sample_period_s"] <= NEWPORT_SAMPLE_PERIOD_MAX_S:
        raise t.error("sample_period_s", f"must lie in (0, {NEWPORT_SAMPLE_PERIOD_MAX_S:g}] s "
                                         "(the meter's sample period, 0.04 s by default); "
                                         f"got {options['sample_period_s']!r}")
    for key, value in options.items():
        if key.endswith(("_a_per_w", "_m2", "_s", "_w_sr")) and value is not None and value < 0:
            raise t.error(key, f"must be >= 0; got {value!r}")
    for key in ("integration_s", "responsivity_a_per_w", "view_area_m2", "focal_px", "sample_size_m"):
        if options.get(key) is not None and not options[key] > 0:
            raise t.error(key, f"must be > 0; got {options[key]!r}")
    if driver == "keithley6485":
        from .keithley6485 import LINE_FREQUENCIES_HZ, nplc_limits

        mains = options["line_frequency_hz"]
        if mains not in LINE_FREQUENCIES_HZ:
            raise t.error("line_frequency_hz", f"expected 50 or 60 (Hz, the mains); got {mains!r}")
        low, high = nplc_limits(mains)
        if not low <= options["nplc"] <= high:
            raise t.error("nplc", f"must lie in [{low:g}, {high:g}] power-line cycles (the Keithley 6485's range at "
                                  f"line_frequency_hz = {mains}); got {options['nplc']!r}")
    if driver == "opencv" and not isinstance(options["device"], (int, str)):
        raise t.error("device", "expected a camera index (integer) or a device path (string); "
                                f"got {options['device']!r}")
    if driver == "raw-tether":
        if options["mode"] not in ("folder", "gphoto2"):
            raise t.error("mode", f"expected 'folder' or 'gphoto2'; got {options['mode']!r}")
        if options["mode"] == "folder" and options["folder"] is None:
            raise t.error("folder", "is required in folder mode (the folder the tethering software writes to)")
        if options["mode"] == "gphoto2" and options["destination"] is None:
            raise t.error("destination", "is required in gphoto2 mode (where downloaded raw files go)")
    t.finish()
    return DeviceConfig(driver, options)


def _baudrates(driver: str) -> tuple[int, ...]:
    """The baud rates a serial detector or light driver supports (its module states them)."""
    if driver == "keithley6485":
        from .keithley6485 import BAUDRATES as keithley
        return keithley
    if driver == "newport1830c":
        from .newport1830c import BAUDRATES as newport
        return newport
    return SERIAL_BAUDRATES


def dump_rig(rig: RigConfig) -> str:
    """The rig as TOML text that :func:`load_rig` reads back to an equal :class:`RigConfig`."""
    lines = ["[rig]", f"name = {_toml(rig.name)}", f"kinematics = {_toml(rig.kinematics)}",
             f"settle_s = {_toml(rig.settle_s)}"]
    for bus in rig.buses.values():
        lines += ["", f"[bus.{bus.name}]", f"driver = {_toml(bus.driver)}", f"baudrate = {bus.baudrate}"]
        if bus.port is not None:
            lines.append(f"port = {_toml(bus.port)}")
    for axis in rig.axes.values():
        lines += ["", f"[axes.{axis.name}]"]
        lines += [f"{k} = {_toml(getattr(axis, k))}" for k in axis.__dataclass_fields__ if k != "name"]
    for role in ("detector", "light"):
        dev = getattr(rig, role)
        if dev is not None:
            lines += ["", f"[{role}]", f"driver = {_toml(dev.driver)}"]
            lines += [f"{k} = {_toml(v)}" for k, v in dev.options.items() if v is not None]
    g = rig.geometry
    lines += ["", "[geometry]"]
    lines += [f"{k} = {_toml(getattr(g, k))}" for k in g.__dataclass_fields__ if k != "collisions"]
    for rule in g.collisions:
        lines += ["", "[[geometry.collision]]", f"name = {_toml(rule.name)}"]
        lines += [f"{j} = {_toml(list(r))}" for j, r in rule.ranges.items()]
    if rig.changer is not None:
        c = rig.changer
        lines += ["", "[changer]", f"sample_deg = {_toml(c.sample_deg)}", f"white_deg = {_toml(c.white_deg)}",
                  f"white_reflectance = {_toml(c.white_reflectance)}"]
    if rig.sample is not None:
        lines += ["", "[sample]"] + [f"{k} = {_toml(v)}" for k, v in rig.sample.items()]
    return "\n".join(lines) + "\n"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {value!r} to TOML")
