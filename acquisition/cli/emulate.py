"""``gonio emulate``: a virtual bench to try every command against.

Starts a wire-level emulator on a pseudo-terminal for every serial device the rig names
(Dynamixel servo buses, the Keithley 6485 or Newport 1830-C meter, the serial shutter),
writes a copy of the rig whose ports point at the ptys, and runs until interrupted. With
the rig's ``[sample]`` (default: a grey Lambertian) the meter reads what the simulated
photocell sees at the positions the emulated servos have reached. The meter and the shutter
answer at the rig's baud rate (a Keithley's buffer of 290 readings takes its 13 s at 9600 baud).

--faults corrupt=0.2,drop=0.1 makes every Dynamixel bus a noisy one from its first reply on
(the drivers' opening reads included): each reply is dropped, has one random byte changed, or
(truncate=P) is cut short, at random with those probabilities, seeded (seed=N, default 0),
independently of what the driver does about it.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

from acquisition.cli.arguments import positive
from acquisition.run.journal import write_file_atomically
from drivers.rig import dump_rig, load_rig


def add_parsers(sub) -> None:
    p = sub.add_parser("emulate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", required=True, type=Path, metavar="RIG.toml")
    p.add_argument("--write-rig", required=True, type=Path, metavar="OUT.toml",
                   help="where to write the copy of the rig that points at the emulators")
    p.add_argument("--no-physics", action="store_true", help="the meter reads 0 A instead of the simulated photocell")
    p.add_argument("--faults", default=None, metavar="corrupt=P,drop=P[,truncate=P][,seed=N]",
                   help="reply faults on every Dynamixel bus from the first reply on, e.g. corrupt=0.2,drop=0.1")
    p.add_argument("--duration-s", type=positive("s"), default=None,
                   help="stop after this long (default: until Ctrl-C)")
    p.set_defaults(func=run)


def run(args) -> int:
    from simulator.emulators.bench import EmulatedBench
    from simulator.emulators.reply_faults import parse_faults

    faults = parse_faults(args.faults) if args.faults is not None else None
    rig = load_rig(args.rig)
    if not args.write_rig.parent.is_dir():
        raise ValueError(f"--write-rig {args.write_rig}: the folder {args.write_rig.parent} does not exist")
    stop = threading.Event()
    previous = (signal.signal(signal.SIGTERM, lambda *_: stop.set())
                if threading.current_thread() is threading.main_thread() else None)
    try:
        with EmulatedBench(rig, physics=not args.no_physics, bus_faults=faults, pace_lines=True) as bench:
            write_file_atomically(args.write_rig, dump_rig(bench.rig).encode())
            for role, port in bench.ports.items():
                print(f"{role:<12} {port}")
            if faults is not None and bench.buses:
                print(f"reply faults on the Dynamixel buses from the first reply: {faults.describe()}")
            print(f"wrote {args.write_rig}; try: gonio status --rig {args.write_rig}   (Ctrl-C to stop)", flush=True)
            try:
                stop.wait(args.duration_s)
            except KeyboardInterrupt:
                pass
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    print("emulators stopped")
    return 0
