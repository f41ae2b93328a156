"""Start-up cost of the command line, against ``python -c "import numpy"``.

    .venv/bin/python benchmarks/bench_startup.py [--runs N] [--rig RIG.toml]

Times, as wall time of a fresh process each run:

- ``python -c "import numpy"`` — the baseline;
- ``gonio --help``;
- ``gonio status --rig R`` on a real bench's rig (default ``examples/bench_rig.toml``:
  four servos on a Dynamixel bus, a Keithley 6485, a serial shutter) whose serial devices
  are emulated byte for byte on pseudo-terminals by this process (what ``gonio emulate``
  does), so the figure includes the real drivers' wire time at the rig's baud rates.

Machines here are shared and noisy, so the commands are run interleaved and the result is
the ratio of medians to the baseline measured in the same run. The bar: both ≤ 2.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from timing import interleaved, median

from drivers.rig import dump_rig, load_rig
from simulator.emulators.bench import EmulatedBench

ROOT = Path(__file__).resolve().parents[1]
GONIO = [sys.executable, "-m", "acquisition.cli"]


def wall_s(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=15, help="runs of each command (default %(default)d)")
    ap.add_argument("--rig", type=Path, default=ROOT / "examples" / "bench_rig.toml")
    args = ap.parse_args()
    with EmulatedBench(load_rig(args.rig)) as bench, tempfile.TemporaryDirectory() as tmp:
        emulated = Path(tmp) / "emulated.toml"
        emulated.write_text(dump_rig(bench.rig))
        commands = {
            'python -c "import numpy"': [sys.executable, "-c", "import numpy"],
            "gonio --help": GONIO + ["--help"],
            f"gonio status --rig {args.rig.name}": GONIO + ["status", "--rig", str(emulated)],
        }
        for cmd in commands.values():  # warm the file cache and the bytecode
            wall_s(cmd)
        run = {name: (lambda c=cmd: subprocess.run(c, check=True, stdout=subprocess.DEVNULL))
               for name, cmd in commands.items()}
        medians = interleaved(run, args.runs, reduce=median)  # a fresh process's best is an outlier
    base = medians['python -c "import numpy"']
    print(f"median of {args.runs} fresh processes each, interleaved")
    print(f"{'command':<40}{'median s':>10}{'ratio':>8}")
    for name, t in medians.items():
        print(f"{name:<40}{t:>10.3f}{t / base:>8.2f}")


if __name__ == "__main__":
    main()
