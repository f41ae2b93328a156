"""Manual control — what a person uses while building the bench:

    gonio ports                          serial ports, with the USB latency timer
    gonio status --rig R                 servos, meter and light, without moving anything
    gonio move --rig R AXIS=DEG [...]    move axes together, verify, print the positions
    gonio read --rig R [--n N]           N detector readings, their mean and standard deviation
    gonio park --rig R                   every axis to its park position
"""

from __future__ import annotations

import math
import statistics
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from acquisition.cli.arguments import integer, positive
from acquisition.run.bench import open_bench
from drivers.rig import CAMERA_DRIVERS, RigConfig, load_rig

MOVE_TIMEOUT_S = 120.0


def add_parsers(sub) -> None:
    p = sub.add_parser("ports",
                       description="List the serial ports of this machine (device, description, USB ids) with their "
                                   "USB latency timer, and advise 1 ms where it is longer: a 16 ms timer makes "
                                   "every servo reply wait 16 ms. Opens nothing. Example: gonio ports")
    p.set_defaults(func=cmd_ports)

    p = sub.add_parser("status",
                       description="gonio status --rig RIG: every servo pinged (model, firmware, position, "
                                   "temperature, error status), the meter's identity and one reading, the light's "
                                   "state; nothing moves and nothing is set (queries only); a device that is off, "
                                   "unplugged or held by another gonio (named) is a line of its own, exit code 1. "
                                   "gonio status DIR: a campaign folder's progress, last sample, faults, time left, "
                                   "and whether a live process runs into it (named) or its last run was interrupted.")
    p.add_argument("folder", nargs="?", type=Path, metavar="DIR", help="a campaign folder")
    p.add_argument("--rig", type=Path, metavar="RIG.toml", help="the rig file")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("move",
                       description="Move the named axes simultaneously. Every target is checked against the "
                                   "axis's soft limits before anything is sent. Exit code 0 only when every "
                                   "axis arrived within its tolerance. Opens only the servo buses: works with the "
                                   "meter and the shutter off or unplugged; a bus another gonio holds (a running "
                                   "campaign) is refused, naming it, before anything is sent.")
    _rig_arg(p)
    p.add_argument("targets", nargs="+", metavar="AXIS=DEG", help="e.g. light_zenith=30 detector_azimuth=-120.5")
    p.add_argument("--timeout-s", type=positive("s"), default=MOVE_TIMEOUT_S,
                   help="give up after this long (default %(default)g)")
    p.set_defaults(func=cmd_move)

    p = sub.add_parser("read",
                       description="Take N readings with the rig's photocell meter (Keithley 6485, Newport 1830-C or "
                                   "the simulated one), the light on (or --light off, for the dark signal), and print "
                                   "each, their mean and standard deviation; the light is off afterwards. No axis "
                                   "moves. Example: gonio read --rig bench.toml --n 20 --light off")
    _rig_arg(p)
    p.add_argument("--n", type=integer(1), default=10, metavar="N", help="number of readings (default %(default)d)")
    p.add_argument("--timeout-s", type=positive("s"), default=10.0, help="timeout per reading (default %(default)g)")
    p.add_argument("--light", choices=("on", "off"), default="on",
                   help="switch the light (shutter) on or off for the readings (default on; off afterwards)")
    p.set_defaults(func=cmd_read)

    p = sub.add_parser("park",
                       description="Move every axis of the rig together to its park_deg (the rig file's rest "
                                   "position), checked against the soft limits first, and print where each arrived; "
                                   "exit code 0 only when all arrived within their tolerance. Example: gonio park "
                                   "--rig bench.toml")
    _rig_arg(p)
    p.add_argument("--timeout-s", type=positive("s"), default=MOVE_TIMEOUT_S,
                   help="give up after this long (default %(default)g)")
    p.set_defaults(func=cmd_park)


def _rig_arg(p) -> None:
    p.add_argument("--rig", required=True, type=Path, metavar="RIG.toml", help="the rig file")


# -- ports ------------------------------------------------------------------------------------
def latency_timer_ms(device: str) -> int | None:
    """The FTDI-style USB latency timer of a ttyUSB port, or None where there is none."""
    path = Path("/sys/bus/usb-serial/devices") / Path(device).name / "latency_timer"
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def cmd_ports(args) -> int:
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    if not ports:
        print("no serial ports found (is the adapter plugged in, and are you in the dialout group?)")
        return 0
    slow = []
    for p in ports:
        timer = latency_timer_ms(p.device)
        timer_text = "-" if timer is None else f"{timer} ms"
        print(f"{p.device:<16} latency {timer_text:>6}  {p.description}  [{p.hwid}]")
        if timer is not None and timer > 1:
            slow.append(p.device)
    for dev in slow:
        name = Path(dev).name
        print(f"advice: {dev} waits {latency_timer_ms(dev)} ms per reply; set 1 ms for the servo bus: "
              f"echo 1 | sudo tee /sys/bus/usb-serial/devices/{name}/latency_timer")
    return 0


# -- status -----------------------------------------------------------------------------------
def cmd_status(args) -> int:
    if (args.folder is None) == (args.rig is None):
        raise ValueError("give either a campaign folder (gonio status DIR) or a rig (gonio status --rig RIG)")
    if args.folder is not None:
        from acquisition.cli.campaign import cmd_folder_status

        return cmd_folder_status(args.folder)
    rig = load_rig(args.rig)
    print(f"rig {rig.name} ({rig.kinematics}, {args.rig})")
    # Every serial port is its own wire: the buses and the meter and light are asked at once,
    # and their reports printed in order.
    tasks = [(_bus_status, rig, bus) for bus in rig.buses.values()] + [(_detector_and_light_status, rig)]
    # Each part on its own: a meter that is off or unplugged leaves the arms' report whole.
    with ThreadPoolExecutor(max_workers=len(tasks)) as pool:
        futures = [pool.submit(*task) for task in tasks]
        ok = True
        for future in futures:
            lines, answered = future.result()
            for line in lines:
                print(line)
            ok &= answered
    return 0 if ok else 1


def _bus_status(rig: RigConfig, bus) -> tuple[list[str], bool]:
    """The report lines of one bus's servos, and whether all answered healthy and as the rig says."""
    axes = [a for a in rig.axes.values() if a.bus == bus.name]
    if bus.driver == "simulated":
        from simulator.bench import simulated_devices

        _, group, _, _ = simulated_devices(rig)
        with group:  # the simulated servos' own report, as a real bus's would be
            at = group.positions_deg()
        return [f"  {a.name:<17} simulated             position {at[a.name]:9.3f} deg" for a in axes], True
    from drivers.dynamixel import ping_all
    from drivers.errors import DeviceError

    try:  # read-only: pings and reads, nothing written
        found = {s.id: s for s in ping_all(bus.port, bus.baudrate, [a.id for a in axes])}
    except DeviceError as exc:  # absent, unplugged, or held by another process (named)
        return [f"  bus {bus.name}: not reachable ({exc})"], False
    lines, ok = [], True
    for a in axes:
        s = found.get(a.id)
        if s is None:
            lines.append(f"  {a.name:<17} id {a.id:<3} NO REPLY on {bus.port} at {bus.baudrate} baud")
            ok = False
            continue
        joint = a.joint_deg(s.position_deg / 360.0)
        errors = ", ".join(s.hardware_errors) or "ok"
        model = s.model if s.model == a.model else f"{s.model} (rig says {a.model}!)"
        ok &= s.model == a.model and not s.hardware_errors
        lines.append(f"  {a.name:<17} id {a.id:<3} {model:<11} fw {s.firmware:<3} position {joint:9.3f} deg  "
                     f"{s.temperature_C:4.0f} °C  {s.voltage_V:4.1f} V  "
                     f"torque {'on' if s.torque_on else 'off'}  {errors}")
    return lines, ok


def _detector_and_light_status(rig: RigConfig) -> tuple[list[str], bool]:
    """The meter's and the light's lines, looked at without changing them (acquisition.run.bench_status)."""
    from acquisition.run.bench_status import describe_detector, describe_light
    from drivers.errors import DeviceError

    lines, ok = [], True
    for role, spec, describe in (("detector", rig.detector, describe_detector), ("light", rig.light, describe_light)):
        if spec is None:
            continue
        try:
            lines.append(f"  {role} {spec.driver}: {describe(rig)}")
        except DeviceError as exc:  # off, unplugged, or held by another process (named)
            lines.append(f"  {role} {spec.driver}: not reachable ({exc})")
            ok = False
    return lines, ok


# -- move / park / read -------------------------------------------------------------------------
def parse_targets(texts: list[str], rig: RigConfig) -> dict[str, float]:
    targets: dict[str, float] = {}
    for text in texts:
        name, sep, value = text.partition("=")
        if not sep:
            raise ValueError(f"target {text!r}: expected AXIS=DEG, e.g. light_zenith=30")
        if name not in rig.axes:
            raise ValueError(f"target {text!r}: no axis {name!r} in {rig.path} (axes: {', '.join(rig.axes)})")
        try:
            deg = float(value)
        except ValueError:
            raise ValueError(f"target {text!r}: {value!r} is not a number of degrees") from None
        if not math.isfinite(deg):
            raise ValueError(f"target {text!r}: {value!r} is not a finite angle")
        if name in targets:  # a repeated axis is a typo for another one, not "the last one wins"
            raise ValueError(f"target {text!r}: axis {name} is given twice ({name}={targets[name]:g} and "
                             f"{name}={deg:g}); give each axis once")
        targets[name] = deg
    return targets


def _report_positions(rig: RigConfig, targets: dict[str, float], positions: dict[str, float]) -> bool:
    arrived = True
    for name, target in targets.items():
        pos = positions[name]
        ok = abs(pos - target) <= rig.axes[name].tolerance_deg
        arrived &= ok
        print(f"  {name:<17} target {target:9.3f}  at {pos:9.3f} deg  {'ok' if ok else 'NOT ARRIVED'}")
    return arrived


def cmd_move(args) -> int:
    rig = load_rig(args.rig)
    targets = parse_targets(args.targets, rig)
    for name, deg in targets.items():  # before anything is opened or sent
        a = rig.axes[name]
        if not a.min_deg <= deg <= a.max_deg:
            raise ValueError(f"axis {name}: target {deg:g} deg is outside the limits "
                             f"[{a.min_deg:g}, {a.max_deg:g}] deg")
    with open_bench(rig, detector=False, light=False) as bench:  # the arms only: the meter may be off
        positions = bench.axes.move(targets, args.timeout_s)
        return 0 if _report_positions(rig, targets, positions) else 1


def cmd_park(args) -> int:
    rig = load_rig(args.rig)
    with open_bench(rig, detector=False, light=False) as bench:  # the arms only: the meter may be off
        positions = bench.axes.park(args.timeout_s)
        return 0 if _report_positions(rig, {n: a.park_deg for n, a in rig.axes.items()}, positions) else 1


def cmd_read(args) -> int:
    if args.n < 1:
        raise ValueError(f"--n {args.n}: need at least one reading")
    rig = load_rig(args.rig)
    if rig.detector is None:
        raise ValueError(f"{rig.path}: the rig has no [detector]")
    if rig.detector.driver in CAMERA_DRIVERS:
        raise ValueError(f"{rig.path}: detector {rig.detector.driver!r} is a camera; "
                         "gonio read needs a photocell meter")
    with open_bench(rig, axes=False) as bench:
        if bench.light is not None:
            bench.light.on() if args.light == "on" else bench.light.off()
        values, unit = [], ""
        for i in range(args.n):
            r = bench.detector.read(args.timeout_s)
            values.append(r.value)
            unit = r.unit
            print(f"  {i + 1:>4}  {r.value:.6e} {unit}")
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    print(f"mean {mean:.6e} {unit}, standard deviation {sd:.3e} {unit} (n = {len(values)})")
    return 0
