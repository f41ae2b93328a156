"""Campaign commands: ``gonio plan``, ``gonio run``, ``gonio export`` (and ``gonio status DIR``)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from acquisition.cli.arguments import new_file, number, tcp_port

# The planner, the runner and numpy load inside the commands: ``gonio --help`` stays lean.

EXIT_INTERRUPTED = 130


def hms(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def add_parsers(sub) -> None:
    p = sub.add_parser("plan",
                       description="Plan CAMPAIGN on RIG: configurations in the full grid (or the campaign's "
                                   "[design]), left out by each reason (symmetry, max-zenith, joint-limits, occlusion, "
                                   "collision; a design's below-horizon, beyond-zenith-limit), to measure, and the "
                                   "estimated hardware duration against the naive order and a lower bound. A fly "
                                   "campaign ([scan] mode = \"fly\") also gets its paths: segments, stop-and-go "
                                   "points, readings, velocity, hours and the time per reading against stop-and-go's "
                                   "per configuration (acquisition.scans.fly).")
    _campaign_on_rig(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--out", type=new_file, metavar="PLAN.json",
                   help="write the ordered configurations and the estimate")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("run",
                       description="Run CAMPAIGN on RIG into DIR, one journalled transaction per sample. Running again "
                                   "on the same folder resumes with the first unmeasured configuration. Ctrl-C (or "
                                   "SIGTERM) stops after the current sample, parks the arms and switches the light "
                                   "off; a second one aborts: the servos stop where they are, the light goes off, "
                                   "nothing parks. The last line of a run that stops says what was read back "
                                   "afterwards: the arms' positions (at park, or where they are, or unreadable) and "
                                   "the light's state. A torque found off fails the run at once, not retried. "
                                   "A fly campaign ([scan] mode = \"fly\") sweeps its paths while the meter streams: "
                                   "one transaction per segment, and a run killed mid-segment flies that segment "
                                   "again from its start. One run per DIR and one owner per serial port: a DIR or "
                                   "a port another gonio holds is refused in one line naming it (exit 1), before "
                                   "anything is written or sent.")
    _campaign_on_rig(p)
    p.add_argument("--out", required=True, type=Path, metavar="DIR")
    p.add_argument("--simulate", action="store_true", help="simulated devices in place of the rig's (a dry run)")
    p.add_argument("--speed", type=number(0), default=0.0, metavar="X",
                   help="with --simulate: run at X times real time (default: as fast as possible)")
    p.add_argument("--new-run", action="store_true", help="move an old run of another campaign aside and start afresh")
    p.add_argument("--calibration", action="append", default=[], type=Path, metavar="CAL.toml",
                   help="a calibration in force (repeatable): its id is recorded with every sample and a copy kept in "
                        "DIR/calibrations/, where gonio process finds it; a white calibration measured on the rig "
                        "(gonio calibrate radiometric white --rig) is white_mode = \"calibration\"'s absolute scale")
    p.add_argument("--monitor", nargs="?", const=8765, default=None, type=tcp_port, metavar="PORT",
                   help="serve the live page of the run (gonio monitor) on 127.0.0.1:PORT (default 8765) while it "
                        "runs, in a process of its own")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("export",
                       description="Write the campaign folder DIR as CSV for a spreadsheet: one row per BRDF sample "
                                   "(a fly scan: per reading) and per reference, in journal order. Columns: seq, kind "
                                   "(sample, dark, white, drift), time_utc (ISO 8601, when the row was committed), "
                                   "theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg, f_r_per_sr and f_r_sigma_per_sr "
                                   "(the BRDF and its standard uncertainty, reduced as gonio process reduces it, with "
                                   "the calibrations in force at run time), valid (1/0), ordinal, reading_index (a fly "
                                   "reading's in its segment), clock_s (the journal's clock), exposure_1_s..., then "
                                   "the raw readings reading_1_A... (W for a power meter; a camera's file_1...). An "
                                   "empty cell is no value; f_r is empty for references, and for every row while the "
                                   "journal holds no white reference (the command says why). Reads the journal only; "
                                   "the file is written whole or not at all. Example: gonio export runs/paint --csv "
                                   "paint.csv")
    p.add_argument("folder", type=Path, metavar="DIR", help="a campaign folder (with journal.sqlite)")
    p.add_argument("--csv", required=True, type=new_file, metavar="OUT.csv",
                   help="the CSV file to write (its folder must exist)")
    p.set_defaults(func=cmd_export)


def _campaign_on_rig(p) -> None:
    p.add_argument("campaign", type=Path, metavar="CAMPAIGN.toml")
    p.add_argument("--rig", required=True, type=Path, metavar="RIG.toml")


def cmd_plan(args) -> int:
    from acquisition.campaign import load_campaign
    from acquisition.methods import method_for
    from acquisition.planner import check_something_to_measure
    from acquisition.run.folder import check_sample
    from acquisition.run.journal import write_file_atomically
    from acquisition.scans.fly import FlyPlan
    from drivers.rig import load_rig

    campaign, rig = load_campaign(args.campaign), load_rig(args.rig)
    check_sample(rig)  # the rig whole, as gonio run checks it
    t0 = time.perf_counter()
    method = method_for(campaign)
    first = method.first_plan(campaign, rig)  # a staged design's: its pilot (flown: sweeps in the specular plane)
    fly = first if isinstance(first, FlyPlan) else None
    plan = first.plan if fly is not None else first
    check_something_to_measure(plan)  # an empty campaign: one line, exit 2, nothing written
    seconds = time.perf_counter() - t0
    summary = plan.summary() if fly is None else fly.summary()
    if args.out:
        doc = plan.to_json() if fly is None else {**plan.to_json(), **fly.summary(), "fly_plan": fly.to_json()}
        write_file_atomically(args.out, json.dumps(doc, indent=1).encode())
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    e = plan.estimate
    print(f"campaign {campaign.name} on rig {rig.name} ({rig.kinematics}), planned in {seconds:.2f} s")
    described = campaign.design.describe()
    if described is not None:
        print(f"  design: {described}, zenith limit {campaign.grid.max_zenith_deg:g} deg")
        if method.staged:  # only the pilot is known before anything is measured
            print(f"  the pilot below{' (flown: sweeps in the specular plane)' if fly is not None else ''}; later "
                  "stages are decided from the data, within the design's budget of planned hours")
        print(f"  configurations in the full design{plan.full_grid:>10,}")
    else:
        print(f"  configurations in the full grid  {plan.full_grid:>10,}")
    if method.staged and fly is not None:  # the pilot's sweeps: no stop-and-go plan to compare with
        _print_fly(fly, stop_and_go=False)
        if args.out:
            print(f"wrote {args.out}")
        return 0
    for reason, n in plan.left_out.items():
        print(f"  left out: {reason:<22} {n:>10,}")
    print(f"  to measure                       {len(plan):>10,}")
    print(f"  estimated hardware time          {hms(e['total_s']):>10}  (motion {hms(e['motion_s'])}, captures "
          f"{hms(e['capture_s'])}, {e['darks']:.0f} darks + {e['whites']:.0f} whites {hms(e['references_s'])})")
    if "naive_order_total_s" in e:  # a flown adaptive pilot's plan is its sweeps' points, in sweep order
        print(f"  naive lexicographic order        {hms(e['naive_order_total_s']):>10}")
        print(f"  lower bound for any order        {hms(e['lower_bound_total_s']):>10}")
    if fly is not None:
        _print_fly(fly)
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _print_fly(fly, stop_and_go: bool = True) -> None:
    """The fly scan's lines of ``gonio plan``: paths, readings, hours against stop-and-go
    (``stop_and_go``: the lines above are a stop-and-go plan of the same configurations)."""
    f = fly.estimate
    seg = fly.segments
    v = sorted({round(sg.velocity_deg_s, 3) for sg in seg})
    print(f"fly scan{' (stop-and-go above)' if stop_and_go else ''}: {len(seg):,} segments, "
          f"{len(fly.points):,} stop-and-go points, {fly.readings:,} readings every {fly.interval_s * 1000:.4g} ms "
          f"(integration {fly.integration_s * 1000:.4g} ms)")
    if seg:
        print(f"  lead-joint velocity              {', '.join(f'{x:g}' for x in v[:4])}"
              f"{' ...' if len(v) > 4 else ''} deg/s")
    print(f"  estimated hardware time          {hms(f['total_s']):>10}  ({f['total_s'] / 3600:.2f} h: moves "
          f"{hms(f['motion_s'])}, streaming {hms(f['fly_s'])}, points {hms(f['capture_s'] - f['fly_s'])}, "
          f"{f['darks']:.0f} darks + {f['whites']:.0f} whites {hms(f['references_s'])})")
    if not stop_and_go:
        print(f"  time per reading                 {f['time_per_reading_s'] * 1000:>8.1f} ms")
        return
    ratio = f["stop_and_go_per_configuration_s"] / f["time_per_reading_s"] if f["time_per_reading_s"] else 0.0
    print(f"  time per reading                 {f['time_per_reading_s'] * 1000:>8.1f} ms  (stop-and-go "
          f"{f['stop_and_go_per_configuration_s']:.3g} s per configuration: {ratio:.1f}x)")


class Progress:
    """A bar with ETA on a terminal; a log line every 10 % otherwise."""

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self._last_decile = -1

    def __call__(self, done: int, total: int, eta_s: float) -> None:
        if self.tty:
            width = 30
            filled = int(width * done / max(total, 1))
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total}  ETA {hms(eta_s)} ")
            if done == total:
                self.stream.write("\n")
            self.stream.flush()
        elif (decile := 10 * done // max(total, 1)) != self._last_decile:
            self._last_decile = decile
            print(f"progress {done}/{total} samples, ETA {hms(eta_s)}", file=self.stream, flush=True)


def cmd_run(args) -> int:
    from acquisition.campaign import load_campaign
    from acquisition.run.runner import RunFault, RunInterrupted, StopSignals
    from acquisition.run.staged import run_campaign
    from drivers.errors import DeviceError, LimitError
    from drivers.rig import load_rig

    if args.speed and not args.simulate:
        raise ValueError("--speed only applies to a simulated run (--simulate)")
    campaign, rig = load_campaign(args.campaign), load_rig(args.rig)
    clock = None
    if args.simulate:
        from simulator.clock import VirtualClock

        clock = VirtualClock(speed=args.speed)
    stop_monitor = _start_monitor(args.out, args.monitor) if args.monitor is not None else None
    try:
        with StopSignals():  # the whole run, the bench's closing included: a second signal aborts
            result = run_campaign(campaign, rig, args.out, simulate=args.simulate, new_run=args.new_run,
                                  progress=Progress(), clock=clock, calibrations=args.calibration)
    except RunInterrupted as exc:
        print(final_line(exc, args.out), file=sys.stderr)
        return EXIT_INTERRUPTED
    except RunFault as exc:
        print(final_line(exc, args.out), file=sys.stderr)
        return 1
    except DeviceError as exc:
        if getattr(exc, "safe_state", None) is None:  # not from a bench that was open: the usual one line
            raise
        print(final_line(exc, args.out), file=sys.stderr)
        return 2 if isinstance(exc, LimitError) else 1
    finally:
        if stop_monitor is not None:
            stop_monitor()
    print(f"{result.samples_done}/{result.samples_planned} samples in {args.out} "
          f"({result.steps_taken} steps this run; {hardware_time(result)})")
    return 0


def final_line(exc, folder: Path) -> str:
    """The last line of a run that stopped: why, what the bench read back once it had made
    itself safe (acquisition.run.safe_state: the arms' positions, the light's state; never what
    was only attempted), and where the journal is."""
    from acquisition.cli import read_back

    return f"gonio run: {exc}{read_back(exc)}; journal in {folder}"


def hardware_time(result) -> str:
    """The run's hardware time as a duration: this session's, and the campaign's in all when
    the session resumed an earlier one (acquisition.run.folder.hardware_times)."""
    if hms(result.campaign_hardware_s) == hms(result.hardware_s):
        return f"hardware time {hms(result.hardware_s)}"
    return f"hardware time {hms(result.hardware_s)} this run, {hms(result.campaign_hardware_s)} in all"


def _start_monitor(folder: Path, port: int):
    """The monitor page of ``folder`` in a process of its own (the run's pace is not shared
    with it); returns its stop(). The folder is made for it to watch — and removed again by
    stop() if the run never wrote into it (a refused run writes nothing)."""
    from acquisition.monitor.server import start_in_process

    made = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        url, stop = start_in_process(folder, "127.0.0.1", port)
    except OSError as exc:
        if made:
            folder.rmdir()
        from acquisition.cli.monitor import serve_error

        raise serve_error("--monitor", "127.0.0.1", port, exc) from None
    print(f"monitor: {url}", flush=True)

    def stop_and_tidy():
        stop()
        if made and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()

    return stop_and_tidy


def cmd_folder_status(folder: Path) -> int:
    from acquisition.run.folder import folder_status
    from acquisition.run.folder_lock import interrupted_by, running

    s = folder_status(folder)
    holder = running(folder)  # "running" only while a live process holds the folder's lock
    print(f"campaign {s['campaign']} in {folder}: {s['done']}/{s['planned']} samples, "
          f"about {hms(s['estimated_left_s'])} left")
    if s["last_sample"]:
        ls = s["last_sample"]
        print(f"  last sample #{ls['ordinal']}: phi_i {ls['phi_i_deg']:.2f} theta_i {ls['theta_i_deg']:.2f} "
              f"phi_o {ls['phi_o_deg']:.2f} theta_o {ls['theta_o_deg']:.2f} deg")
    last = s["runs"][-1]["run_id"] if s["runs"] else None
    for r in s["runs"]:
        if r["stopped_utc"]:
            state = f"{r['stopped_utc']}  {r['status']}  {r['message'] or ''}"
        elif holder is not None and r["run_id"] == last:
            state = "running"
        else:  # no live process holds the folder: the run was cut short (killed, crashed, a power cut)
            state = "interrupted (its process is gone); resumable: run the same gonio run command again"
        print(f"  run {r['run_id']}: {r['started_utc']} – {state}")
    gone = None if holder is not None else interrupted_by(folder)
    if holder is not None:
        print(f"  running now: {holder.describe()}")
    elif gone is not None:
        print(f"  its last runner, {gone.describe()}, ended without letting go of the folder (killed?)")
    return 0


def cmd_export(args) -> int:
    from acquisition.products.export import export_csv

    got = export_csv(args.folder, args.csv)
    print(f"wrote {got.rows} rows ({got.samples} BRDF samples) to {args.csv}")
    if got.no_f_r:
        print(f"gonio export: f_r left empty: {got.no_f_r}", file=sys.stderr)
    return 0
