"""What one simultaneous move of four Dynamixel servos costs on the bus, at 57600 and 1 000 000 baud.

The real driver and SDK talk to the emulator over a pty. Two measurements per baud rate, then one
of reply faults:

1. *Bus cost.* Motion time is virtual (the driver and the emulated servos share a
   VirtualClock, so the profile wait costs nothing) while the emulator passes wire time and
   the servos' Return Delay Time in real time (factory 500 us, and 0 at 1 Mbps). Per move:
   packets and bytes each way, wall time against the wire-time lower bound measured in the
   same run (bytes x 10 / baud plus one return delay per reply), and CPU time
   (``time.process_time``, whole process, which includes the emulator's thread; the driver
   thread's own share from ``time.thread_time``).
2. *End to end.* Everything in real time: wall time of a move against its profile time plus
   the same wire bound, which shows what polling adds.
3. *Reply faults from the first reply.* What ``gonio move`` does against ``gonio emulate
   --faults``: :data:`FAULT_MOVES` move-equivalents per fault rate, each opening the bus
   anew (ping, model check, the control-table reads, the torque, mode and profile writes),
   moving all four axes, reading the positions back (verify) and closing, on an emulator
   whose every reply, from the first one on, is dropped or has one random byte corrupted at
   random at the given rate (seeded, :class:`~simulator.emulators.reply_faults.ReplyFaults`).
   Printed: the move-equivalents that completed and verified, and the instructions and wall
   time per move-equivalent as ratios to the fault-free ones measured in the same run
   (:mod:`benchmarks.timing`), for the one retry policy
   (:data:`drivers.dynamixel.retry.ATTEMPTS` attempts per transaction) against the four
   attempts the link had before it. The bar: 9/9 at 20 % corrupted + 10 % dropped. Motion
   time virtual; the pty's reply allowance shortened to :data:`FAULT_ALLOWANCE_S`, which
   changes nothing but the run time on a quiet machine (on a busy one, a reply later than
   that would count as one more lost).

Run: ``.venv/bin/python benchmarks/bench_bus.py`` (about 10 s, plus about four minutes for
table 3; ``--faults`` prints table 3 alone). Not part of the test suite.
"""

from __future__ import annotations

import sys
import time

from timing import best_of

from drivers.axis_config import AxisConfig
from drivers.clock import SYSTEM_CLOCK
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.retry import ATTEMPTS
from drivers.dynamixel.units import profile_acceleration_units, profile_time_s, profile_velocity_units
from drivers.errors import DeviceError
from simulator.clock import VirtualClock
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo
from simulator.emulators.reply_faults import ReplyFaults

IDS = (1, 2, 3, 4)
POSES = ({f"j{i}": 10.0 * i for i in IDS}, {f"j{i}": -10.0 * i for i in IDS})
MOVES = {57600: 20, 1_000_000: 60}
REAL_MOVES = 3
BAUD_CODES = {57600: 1, 1_000_000: 3}
FACTORY_RETURN_DELAY = 250  # x 2 us
FAULT_RATES = ((0.0, 0.0), (0.05, 0.025), (0.10, 0.05), (0.20, 0.10), (0.30, 0.15))  # corrupt, drop
FAULT_MOVES = 9
FAULT_SEED = 11
FAULT_ALLOWANCE_S = 0.05
#: The retry counts compared: the policy's, and the four attempts the link had before it.
FAULT_POLICIES = {"policy": None, "4 tries": 3}
BAR = (0.20, 0.10)  # corrupt, drop: every move-equivalent must complete


def servos(baud: int, return_delay: int = FACTORY_RETURN_DELAY) -> list[SimServo]:
    return [SimServo(i, registers={"Baud Rate": BAUD_CODES[baud], "Return Delay Time": return_delay}) for i in IDS]


def axes() -> list[AxisConfig]:
    return [AxisConfig(name=f"j{i}", bus="arm", id=i, model="XM430-W350", min_deg=-90.0, max_deg=90.0,
                       max_velocity_deg_s=180.0, max_acceleration_deg_s2=1800.0) for i in IDS]


def bus_cost(baud: int, moves: int, return_delay: int = FACTORY_RETURN_DELAY) -> dict[str, float]:
    clock = VirtualClock()
    with DynamixelEmulator(servos(baud, return_delay), baudrate=baud, clock=clock, wire_clock=SYSTEM_CLOCK) as emu, \
            DynamixelBus(emu.port, baud, axes(), clock=clock) as bus:
        bus.move(POSES[1], 10.0)  # warm up
        return_delay_s = emu.servo(1).return_delay_s
        s0 = emu.stats()
        wall0, cpu0, thread0 = time.perf_counter(), time.process_time(), time.thread_time()
        for k in range(moves):
            bus.move(POSES[k % 2], 10.0)
        wall, cpu, thread = (time.perf_counter() - wall0, time.process_time() - cpu0, time.thread_time() - thread0)
        s1 = emu.stats()
    d = {key: (s1[key] - s0[key]) / moves for key in s0}
    wire_s = (d["bytes_in"] + d["bytes_out"]) * 10 / baud + d["packets_out"] * return_delay_s
    return {**d, "wire_s": wire_s, "wall_s": wall / moves, "cpu_s": cpu / moves, "thread_s": thread / moves}


def end_to_end(baud: int, moves: int) -> dict[str, float]:
    with DynamixelEmulator(servos(baud), baudrate=baud) as emu, \
            DynamixelBus(emu.port, baud, axes()) as bus:
        bus.move(POSES[1], 10.0)
        profile = max(profile_time_s(round(20.0 * i * 4096 / 360), profile_velocity_units(c),
                                     profile_acceleration_units(c)) for i, c in zip(IDS, axes()))
        s0 = emu.stats()
        wall0 = time.perf_counter()
        for k in range(moves):
            bus.move(POSES[k % 2], 10.0)
        wall = (time.perf_counter() - wall0) / moves
        s1 = emu.stats()
        return_delay_s = emu.servo(1).return_delay_s
    d = {key: (s1[key] - s0[key]) / moves for key in s0}
    wire_s = (d["bytes_in"] + d["bytes_out"]) * 10 / baud + d["packets_out"] * return_delay_s
    return {"profile_s": profile, "wire_s": wire_s, "wall_s": wall, "packets_in": d["packets_in"]}


def gonio_moves(retries: int | None, corrupt: float, drop: float, moves: int) -> dict[str, float]:
    """``moves`` move-equivalents of ``gonio move`` (open the bus anew, move all four axes, read
    the positions back, close) on a bus whose replies are faulty from the first one on."""
    clock = VirtualClock()
    faults = ReplyFaults(corrupt=corrupt, drop=drop, seed=FAULT_SEED)
    completed, sent, failures = 0, 0, []
    with DynamixelEmulator(servos(57600), clock=clock, faults=faults) as emu:
        def run():
            nonlocal completed, sent
            for k in range(moves):
                targets = {name: (-1) ** k * (deg + 2.0 * (k % 5)) for name, deg in POSES[0].items()}
                bus = None
                try:
                    bus = DynamixelBus(emu.port, 57600, axes(), clock=clock, retries=retries,
                                       reply_allowance_s=FAULT_ALLOWANCE_S)
                    got = bus.move(targets, 10.0)
                    back = bus.positions_deg()
                    completed += all(abs(got[n] - targets[n]) <= bus.axes[n].config.tolerance_deg
                                     and abs(back[n] - targets[n]) <= bus.axes[n].config.tolerance_deg for n in targets)
                except DeviceError as exc:
                    failures.append(str(exc))
                finally:
                    if bus is not None:
                        sent += bus._link.transactions
                        bus.close()
        wall, _ = best_of(run)
        made = emu.stats()["packets_out"] + emu.replies_dropped
        dropped, corrupted = emu.replies_dropped, emu.replies_corrupted
    return {"completed": completed, "sent": sent / moves, "wall": wall / moves, "failures": failures,
            "dropped": dropped / max(made, 1), "corrupted": corrupted / max(made, 1)}


def fault_table() -> None:
    print(f"gonio move against reply faults from the first reply ({len(IDS)} servos, 57600 baud, {FAULT_MOVES} "
          f"move-equivalents per rate: open the bus, move, verify, close; seed {FAULT_SEED})")
    print(f"policy: the one retry policy, {ATTEMPTS} attempts per transaction; 4 tries: the link's count before it")
    names = list(FAULT_POLICIES)
    print(f"{'injected %':>15} {'measured %':>15} {'moves completed':>17} {'instructions/move':>19} {'wall/move':>19}")
    print(f"{'corrupt':>8} {'drop':>6} {'corrupt':>8} {'drop':>6} " + "".join(f"{n:>9}" for n in names) + " "
          + "".join(f"{n:>10}" for n in names) + " " + "".join(f"{n:>10}" for n in names))
    base: dict[str, dict[str, float]] = {}
    bar_met = None
    for corrupt, drop in FAULT_RATES:
        rows = {name: gonio_moves(retries, corrupt, drop, FAULT_MOVES) for name, retries in FAULT_POLICIES.items()}
        if not base:
            base = rows
        first = rows[names[0]]
        print(f"{100 * corrupt:>8.1f} {100 * drop:>6.1f} "
              f"{100 * first['corrupted']:>8.1f} {100 * first['dropped']:>6.1f} "
              + "".join(f"{rows[n]['completed']:>6d}/{FAULT_MOVES:<2d}" for n in names) + " "
              + "".join(f"{rows[n]['sent'] / base[n]['sent']:>9.2f}x" for n in names) + " "
              + "".join(f"{rows[n]['wall'] / base[n]['wall']:>9.2f}x" for n in names))
        for n in names:
            for failure in rows[n]["failures"][:2]:
                print(f"{'':>17}{n} failed: {failure}")
        if (corrupt, drop) == BAR:
            bar_met = first["completed"] == FAULT_MOVES
    print(f"instructions/move and wall/move: per move-equivalent attempted, relative to the fault-free one of the same "
          f"column ({base[names[0]]['sent']:.0f} instructions for the policy); measured %: of the replies the servos "
          f"made, for the policy")
    if bar_met is not None:
        print(f"bar: {FAULT_MOVES}/{FAULT_MOVES} move-equivalents at {100 * BAR[0]:g} % corrupted + {100 * BAR[1]:g} % "
              f"dropped from the first reply: {'met' if bar_met else 'NOT MET'}")


def main() -> None:
    if "--faults" in sys.argv[1:]:
        fault_table()
        return
    print("Bus cost of one move of 4 XM430 servos (motion virtual, wire and return delay real)")
    print(f"{'baud':>9} {'RDT us':>6} {'pkt in':>7} {'pkt out':>8} {'B in':>6} {'B out':>6} {'wire ms':>8} "
          f"{'wall ms':>8} {'wall/wire':>9} {'CPU ms':>7} {'drv CPU ms':>10} {'CPU/wall':>8}")
    runs = [(baud, moves, FACTORY_RETURN_DELAY) for baud, moves in MOVES.items()] + [(1_000_000, 60, 0)]
    for baud, moves, return_delay in runs:
        r = bus_cost(baud, moves, return_delay)
        print(f"{baud:>9} {2 * return_delay:>6} {r['packets_in']:>7.1f} {r['packets_out']:>8.1f} "
              f"{r['bytes_in']:>6.0f} {r['bytes_out']:>6.0f} "
              f"{r['wire_s'] * 1e3:>8.2f} {r['wall_s'] * 1e3:>8.2f} {r['wall_s'] / r['wire_s']:>9.2f} "
              f"{r['cpu_s'] * 1e3:>7.2f} {r['thread_s'] * 1e3:>10.2f} {r['cpu_s'] / r['wall_s']:>8.2f}")
    print()
    print("End to end, all real time (4 servos, 20-80 deg at 180 deg/s, poll every 20 ms)")
    print(f"{'baud':>9} {'profile ms':>10} {'wire ms':>8} {'wall ms':>8} {'wall/(profile+wire)':>20} {'pkt in':>7}")
    for baud in MOVES:
        r = end_to_end(baud, REAL_MOVES)
        print(f"{baud:>9} {r['profile_s'] * 1e3:>10.1f} {r['wire_s'] * 1e3:>8.2f} {r['wall_s'] * 1e3:>8.1f} "
              f"{r['wall_s'] / (r['profile_s'] + r['wire_s']):>20.2f} {r['packets_in']:>7.1f}")
    print()
    fault_table()


if __name__ == "__main__":
    main()
