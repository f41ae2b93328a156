"""What one simultaneous move of four Dynamixel servos costs on the bus, at 57600 and 1 000 000 baud.

The real driver and SDK talk to the emulator over a pty. Two measurements per baud rate, then one
of reply faults:

1. *Bus cost.* Motion time is virtual (the driver and the emulated servos share a
   VirtualClock, so the profile wait costs nothing) while the emulator passes wire time and
   the servos' Return Delay Time in real time (factory 500 us, and 0 at 1 Mbps). Per move: packets and bytes each way, wall
   time against the wire-time lower bound measured in the same run (bytes x 10 / baud plus
   one return delay per reply), and CPU time (``time.process_time``, whole process, which
   includes the emulator's thread; the driver thread's own share from ``time.thread_time``).
2. *End to end.* Everything in real time: wall time of a move against its profile time plus
   the same wire bound, which shows what polling adds.
3. *Reply faults.* Moves completed out of :data:`FAULT_MOVES` when each status packet is
   dropped, or sent with a bad CRC, at random at a given rate (seeded,
   :meth:`~simulator.emulators.dynamixel.DynamixelEmulator.fault_rates`), and instructions sent
   per move relative to the fault-free move; against the same moves with a Sync Read that is
   sent again whole on a bad reply (as the bus did before it read the servos that missed one
   alone). Motion time virtual; the pty's reply allowance shortened to
   :data:`FAULT_ALLOWANCE_S`, which changes nothing but the run time on a quiet machine (on a
   busy one, a reply later than that would count as one more lost).

Run: ``.venv/bin/python benchmarks/bench_bus.py`` (about 10 s, plus a minute and a half for
table 3; ``--faults`` prints table 3 alone). Not part of the test suite.
"""

from __future__ import annotations

import sys
import time

from drivers.axis_config import AxisConfig
from drivers.clock import SYSTEM_CLOCK
from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.units import profile_acceleration_units, profile_time_s, profile_velocity_units
from drivers.errors import DeviceError, DeviceTimeoutError
from simulator.clock import VirtualClock
from simulator.emulators import dynamixel_protocol as p
from simulator.emulators.dynamixel import DynamixelEmulator, SimServo

IDS = (1, 2, 3, 4)
POSES = ({f"j{i}": 10.0 * i for i in IDS}, {f"j{i}": -10.0 * i for i in IDS})
MOVES = {57600: 20, 1_000_000: 60}
REAL_MOVES = 3
BAUD_CODES = {57600: 1, 1_000_000: 3}
FACTORY_RETURN_DELAY = 250  # x 2 us
FAULT_RATES = ((0.0, 0.0), (0.05, 0.025), (0.10, 0.05), (0.20, 0.10), (0.30, 0.15), (0.40, 0.20))  # corrupt, drop
FAULT_MOVES = 20
FAULT_SEED = 11
FAULT_ALLOWANCE_S = 0.05


class WholeSyncReadRetried(DynamixelBus):
    """The bus as it was: the whole Sync Read sent again (the link's retries) on any bad reply."""

    def _read_each(self, address, length, servos, timeout_s=1.0):
        ids = [s.id for s in servos]
        for _ in range(self._link.retries + 1):
            replies, missing = self._link.sync_read_answers(address, length, ids)
            if not missing:
                return replies, []
        raise DeviceTimeoutError(self._link.device(missing[0]), f"sync read at {address}: no valid reply "
                                 f"after {self._link.retries + 1} attempt(s)")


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


def under_faults(bus_class: type[DynamixelBus], corrupt: float, drop: float, moves: int) -> dict[str, float]:
    """Moves of all four axes (each to a new place) at the given reply fault rates."""
    clock = VirtualClock()
    with DynamixelEmulator(servos(57600), clock=clock) as emu, \
            bus_class(emu.port, 57600, axes(), clock=clock, reply_allowance_s=FAULT_ALLOWANCE_S) as bus:
        emu.clear_log()
        emu.fault_rates(corrupt, drop, seed=FAULT_SEED)
        link = bus._link
        sent0, completed = link.transactions, 0
        made0, dropped0, corrupted0 = (emu.stats()["packets_out"] + emu.replies_dropped, emu.replies_dropped,
                                       emu.replies_corrupted)
        for k in range(moves):
            targets = {name: (-1) ** k * (deg + 2.0 * (k % 5)) for name, deg in POSES[0].items()}
            try:
                got = bus.move(targets, 10.0)
            except DeviceError:
                continue
            completed += all(abs(got[n] - targets[n]) <= bus.axes[n].config.tolerance_deg for n in targets)
        sent = link.transactions - sent0
        alone = len(emu.received(p.READ))
        replies = emu.stats()["packets_out"] + emu.replies_dropped - made0  # made while faults were on
        dropped, corrupted = emu.replies_dropped - dropped0, emu.replies_corrupted - corrupted0
        emu.fault_rates(0.0, 0.0)  # let close() talk to the servos
    return {"completed": completed, "sent": sent / moves, "alone": alone / moves,
            "dropped": dropped / max(replies, 1), "corrupted": corrupted / max(replies, 1)}


def fault_table() -> None:
    print(f"Moves completed against reply faults ({len(IDS)} servos, 57600 baud, {FAULT_MOVES} moves per rate, "
          f"seed {FAULT_SEED})")
    print("alone: the servos missing from a Sync Read are read alone (the bus); whole: the Sync Read is sent again")
    print(f"{'injected %':>15} {'measured %':>15} {'moves completed':>17} {'instructions/move':>19} "
          f"{'reads alone':>12}")
    print(f"{'corrupt':>8} {'drop':>6} {'corrupt':>8} {'drop':>6} {'alone':>8} {'whole':>8} {'alone':>9} {'whole':>9} "
          f"{'per move':>12}")
    base = {}
    for corrupt, drop in FAULT_RATES:
        now = under_faults(DynamixelBus, corrupt, drop, FAULT_MOVES)
        before = under_faults(WholeSyncReadRetried, corrupt, drop, FAULT_MOVES)
        if not base:
            base = {"now": now["sent"], "before": before["sent"]}
        print(f"{100 * corrupt:>8.1f} {100 * drop:>6.1f} {100 * now['corrupted']:>8.1f} {100 * now['dropped']:>6.1f} "
              f"{now['completed']:>5d}/{FAULT_MOVES:<2d} {before['completed']:>5d}/{FAULT_MOVES:<2d} "
              f"{now['sent'] / base['now']:>8.2f}x {before['sent'] / base['before']:>8.2f}x {now['alone']:>12.2f}")
    print(f"instructions/move: sent per move attempted (a failed move ends early), relative to the fault-free move "
          f"({base['now']:.0f} instructions); measured %: of the replies the servos made, for 'alone'")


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
        print(f"{baud:>9} {2 * return_delay:>6} {r['packets_in']:>7.1f} {r['packets_out']:>8.1f} {r['bytes_in']:>6.0f} {r['bytes_out']:>6.0f} "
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
