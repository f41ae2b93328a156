"""The runner: a plan on a bench, journalled sample by sample, resumable after anything.

The sequence of steps is a pure function of the plan, the campaign's reference cadence
and the hardware times recorded in the journal: a dark before sample 0 and every
``dark_every`` samples, a white reference at the start, whenever ``white_every_s`` of
hardware time has passed, and at the end (with ``white_mode = "calibration"`` these are
``drift`` rows: the white configuration measured on the sample, :mod:`acquisition.run.white`).
On resume the committed rows say where the sequence stands; with a simulated bench the
world (arm positions, clock, lamp) resumes from the last row (``World.resume``), so a
resumed campaign yields exactly the rows of an uninterrupted one.

Ctrl-C or SIGTERM (:class:`StopSignals`): the current step is finished (a failed attempt is
not retried once a stop was asked), then the arms stop, the light goes off, the arms park and
the devices close. A second Ctrl-C or SIGTERM aborts: the step in flight is abandoned, the
servos stop where they are (:meth:`acquisition.run.bench.Bench.abort`: every wait of a move
acts on it within a fraction of a second), the light goes off and nothing parks; a signal
while the run is already stopping (parking, closing) aborts the same way. A device fault
that survives the drivers' own recovery and ``retries`` attempts stops the run like the first
Ctrl-C, with a message naming the device and the fault; a torque found off
(:class:`~drivers.errors.TorqueOff`) is not retried. Whichever way it stops, the bench reads
the arms and the light back before it closes (:mod:`acquisition.run.safe_state`), and the
exception carries that reading as ``safe_state``: ``gonio run``'s last line.
"""

from __future__ import annotations

import itertools
import logging
import signal
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Callable

from acquisition.planner import Plan
from acquisition.run.captures import read_timeout_s, set_integration, store_capture
from acquisition.run.journal import Journal, Row, utc_now
from acquisition.run.schedule import DARK, ITEM, MOVE_TIMEOUT_S, dark_items, reference_steps, takes_darks
from acquisition.scans.fly import FlyItem, FlyPlan
from acquisition.scans.flyer import segment_deadline_s
from drivers.errors import DeviceError, LimitError, MoveAborted, TorqueOff
from drivers.roles import Camera, ReportsServoStatus

log = logging.getLogger(__name__)

#: Row kinds of the white cadence: the standard measured, or the sample at the white
#: configuration (white_mode = "calibration").
WHITE_KINDS = ("white", "drift")


class RunInterrupted(Exception):
    """The run stopped on Ctrl-C / SIGTERM; the journal is resumable."""


class RunFault(Exception):
    """A device fault stopped the run; the journal is resumable after repair."""


class EpochClock:
    """Wall-clock seconds (time.time) for journal stamps of real benches."""

    def now(self) -> float:
        return time.time()


@dataclass
class Step:
    kind: str  # "sample", "dark", "white" or "drift" (the white configuration on the sample); a fly scan's "segment"
    ordinal: int  # plan position of the sample (for references: of the sample they precede)
    item: int | None = None  # the run's item (a point or a fly scan's segment) it is, or precedes


class StopSignals:
    """SIGINT and SIGTERM while a run is on (module notes).

    The first asks the run to stop after the current step (:attr:`requested`); the second
    aborts (:attr:`aborted`): every bench being watched is aborted (:meth:`Bench.abort`, flags
    only) and, while steps run, a KeyboardInterrupt abandons the step in flight. Once the run
    is making itself safe (:attr:`stopping`: parking, closing the bench) any signal aborts and
    none raises, so the safety actions and the reading back always complete.

    Installed for the ``with`` block, in the main thread only. Scopes nest: inside an
    installed one (``gonio run`` installs one around the whole run, bench closing included)
    ``with StopSignals() as s`` gives the installed one, so a runner and its command share
    one state.
    """

    def __init__(self):
        self.requested = False
        self.aborted = False
        self.stopping = False
        self._benches: list = []
        self._old: dict = {}

    def watch(self, bench) -> None:
        """Abort ``bench`` on the second signal (at once if that has come already)."""
        if bench not in self._benches:
            self._benches.append(bench)
        if self.aborted:
            bench.abort()

    def _handler(self, signum, frame):
        if not (self.requested or self.stopping):
            self.requested = True
            log.warning("stopping after the current step (again to abort: the arms stop where they are)")
            return
        first = not self.aborted
        self.aborted = True
        for bench in self._benches:
            bench.abort()
        if first:
            log.warning("aborting: the arms stop where they are, the light goes off")
            if not self.stopping:
                raise KeyboardInterrupt

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is not threading.main_thread():
            return self
        installed = getattr(signal.getsignal(signal.SIGINT), "__self__", None)
        if isinstance(installed, StopSignals):
            return installed
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


class PointItems(Sequence):
    """A stop-and-go plan's items: one point a configuration, in plan order (made as asked:
    a million-configuration plan holds no million items)."""

    def __init__(self, n: int):
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):  # an int index only: the runner's
        if not 0 <= i < self.n:
            raise IndexError(i)
        return FlyItem("point", i, (i,))


class Runner:
    """Runs ``plan`` on an open ``bench``, journalling into ``journal``: its configurations
    stop and go, or — with ``fly`` — the fly plan's items, its segments flown by the bench's
    flyer (:class:`acquisition.scans.flyer.SegmentFlyer`: prepare, the move to the start,
    kickoff, complete; stopped on any failure), one journal row a segment.

    Row references (``ordinal``) count items: a reference's ordinal is the item it precedes;
    a point's is its plan position; a segment's its index among the plan's segments. Items
    commit in order, so the journal's rows say how far a run got.

    Parameters
    ----------
    fly : acquisition.scans.fly.FlyPlan or None
        A fly scan's plan (its ``plan`` is ``plan``); None: stop and go.
    retries : int
        Attempts per step after a device fault (the drivers' own recovery comes first).
    progress : callable(done, total, eta_s) or None
    prompt : callable(action, message) or None
        The operator's prompt in ``white_mode = "operator"`` (default: the terminal).
    calibration_ids : list of str
        Ids of the calibrations in force, recorded in every row.
    white : calibration.flatfield.WhiteReference or None
        The white calibration in force; ``white_mode = "calibration"`` needs its measured level.
    """

    def __init__(self, plan: Plan, bench, journal: Journal, *, fly: FlyPlan | None = None, retries: int = 2,
                 progress: Callable[[int, int, float], None] | None = None, calibration_ids=(), software_version="0",
                 prompt: Callable[[str, str], None] | None = None, white=None):
        self.plan, self.bench, self.journal = plan, bench, journal
        self.fly = fly
        self.items: Sequence[FlyItem] = fly.items if fly is not None else PointItems(len(plan))
        # configurations measured before each item; the items a dark precedes
        self._covered: Sequence[int]
        if fly is None:
            self._covered = range(len(plan) + 1)
            self._dark_before = dark_items(plan.campaign, plan.rig, len(plan))
        else:
            sizes = [len(it.configurations) for it in fly.items]
            self._covered = [0, *itertools.accumulate(sizes)]
            self._dark_before = dark_items(plan.campaign, plan.rig, sizes)
        self.campaign = plan.campaign
        self.retries = retries
        self.progress = progress
        self.calibration_ids = list(calibration_ids)
        self.software_version = software_version
        # journal times: the simulated world's (or a shared virtual) clock, else the wall clock
        if bench.world is not None:
            self.stamp_clock = bench.world.clock
        elif hasattr(bench.clock, "advance"):
            self.stamp_clock = bench.clock
        else:
            self.stamp_clock = EpochClock()
        self.captures = journal.folder / "captures"
        self._integration_s: float | None = None  # the meter's, as read back (run sets it)
        self._camera = isinstance(bench.detector, Camera)
        from acquisition.run.white import white_strategy

        self.white = white_strategy(self.campaign, plan.rig, bench, MOVE_TIMEOUT_S, journal=journal, prompt=prompt,
                                    white=white)
        self._failed: list[str] = []  # the current step's failed attempts
        if self.campaign.dark_every and not takes_darks(self.campaign, plan.rig):
            log.info("dark references skipped: the detector declares itself dark-corrected")

    # -- the deterministic sequence ---------------------------------------------------------
    def _state(self):
        last = self.journal.last()
        seq = 0 if last is None else last.seq + 1
        done = self.journal.count("sample") + self.journal.count("segment")  # items commit in order
        whites = list(self.journal.rows(self.white.kind))
        darks = {r.ordinal for r in self.journal.rows("dark")}
        return last, seq, done, (whites[-1].t_end_s if whites else None), {r.ordinal for r in whites}, darks

    def _restore_world(self, last: Row | None) -> None:
        """A simulated bench continues exactly where the journal stops."""
        if self.bench.world is not None and last is not None:  # every committed step leaves the sample in the beam
            self.bench.world.resume(last.joints, last.t_end_s, last.device_state)

    def _step(self, kind: str, i: int) -> Step:
        """Item ``i``'s step (``kind`` ITEM) or the reference that precedes it."""
        if kind != ITEM:
            return Step("dark" if kind == DARK else self.white.kind, i, i)
        it = self.items[i]
        return Step("sample" if it.kind == "point" else "segment", it.ordinal, i)

    def steps_from(self, done: int, whites: set[int], darks: set[int]):
        """The remaining steps by the cadence of :mod:`acquisition.run.schedule` (the white one
        decided from the hardware time as it passes)."""
        for kind, i in reference_steps(self.campaign, len(self.items), done, self._dark_before, darks, whites,
                                       lambda: self._last_white_t, self.stamp_clock.now):
            yield self._step(kind, i)

    # -- one step -------------------------------------------------------------------------------
    def _capture(self, seq: int) -> tuple[list, list]:
        """Every exposure × repeat at the present position: (readings, files)."""
        readings, files = [], []
        det = self.bench.detector
        for e, exposure in enumerate(self.campaign.exposures_s):
            values = []
            for r in range(self.campaign.repeats):
                if not self._camera:
                    values.append(det.read(read_timeout_s(exposure, False)).value)
                    continue
                shot = det.capture(exposure, read_timeout_s(exposure, True))
                files.append(self._store(shot, f"{seq:07d}_e{e}_r{r}"))
                values.append(files[-1])
            readings.append(values)
        return readings, files

    def _store(self, shot, stem: str) -> str:
        """Copy a capture into the folder atomically; returns its path relative to the folder."""
        self.captures.mkdir(exist_ok=True)
        return str(store_capture(shot, self.captures / stem, self.bench).relative_to(self.journal.folder))

    def _do(self, step: Step, seq: int, run_id: int) -> None:
        """Measure one step and commit its row."""
        if step.kind == "segment":
            return self._fly_segment(step, seq, run_id)
        t_start = self.stamp_clock.now()
        config, positions, readings, files = self._measure(step, seq)
        self._commit(step, seq, run_id, t_start, config, positions, readings, files)

    def _fly_segment(self, step: Step, seq: int, run_id: int) -> None:
        """Fly one segment with the bench's flyer and commit its one row: prepared (checked
        before anything moves, even to the start), the arms to its start, kicked off,
        completed. A kill mid-segment leaves no row: a resumed run flies it again from its
        start (the simulated photocell's noise is keyed by the segment: it reads what it would
        have)."""
        from drivers.kinematics import joints_to_angles

        t_start = self.stamp_clock.now()
        assert self.fly is not None and step.item is not None  # segment steps are a fly plan's items
        item = self.fly.items[step.item]
        seg, rig, bench = item.flown_segment, self.fly.rig, self.bench
        flyer = bench.flyer()
        flyer.prepare(seg, item.count, self.fly.interval_s, segment_deadline_s(item.count, self.fly.interval_s,
                                                                               seg.duration_s),
                      integration_s=self._integration_s or self.fly.integration_s)
        bench.axes.move(self.white.targets(dict(seg.start_deg), "sample"), MOVE_TIMEOUT_S)
        flyer.kickoff()
        got = flyer.complete()
        config = tuple(float(v) for v in joints_to_angles(rig.kinematics, dict(seg.start_deg)))
        record = {"item": step.item, "segment": seg.to_json(), "configurations": list(item.configurations),
                  "count": item.count, **got.to_json()}
        self._commit(step, seq, run_id, t_start, config, bench.axes.positions_deg(), [[float(v) for v in got.values]],
                     [], extra_state={"fly": record})

    def _measure(self, step: Step, seq: int):
        """The step's (configuration, positions, readings, files), measured."""
        bench, c = self.bench, self.campaign
        config: tuple[float | None, float | None, float | None, float | None]  # (φi, θi, φo, θo); None: a dark
        if step.kind in WHITE_KINDS:
            from drivers.kinematics import solve_joints

            joints, _ = solve_joints(self.plan.rig.kinematics, *c.white_config_deg, self.plan.rig.limits)
            targets = self.white.targets({k: float(v) for k, v in joints.items()}, step.kind)
            config = c.white_config_deg
        elif step.kind == "sample":
            targets = self.white.targets(dict(self.plan.targets(step.ordinal)), step.kind)
            config = self.plan.configuration(step.ordinal)
        else:
            targets, config = None, (None, None, None, None)
        if step.kind == "white":
            with self.white.standard_in_beam(bench, step.ordinal):
                positions = bench.axes.move(targets, MOVE_TIMEOUT_S)
                readings, files = self._capture(seq)
        else:
            positions = bench.axes.move(targets, MOVE_TIMEOUT_S) if targets else bench.axes.positions_deg()
            if step.kind == "dark":
                with bench.light_off():
                    readings, files = self._capture(seq)
            else:
                readings, files = self._capture(seq)
        return config, positions, readings, files

    def _commit(self, step: Step, seq: int, run_id: int, t_start: float, config, positions, readings, files,
                extra_state: dict | None = None) -> None:
        """The step's row, with the world's state, the retries, the meter's integration, the
        servos' temperatures and the calibrations in force (one transaction)."""
        bench, c = self.bench, self.campaign
        state = {} if bench.world is None else bench.world.state()
        state.update(extra_state or {})
        if self._failed:  # retried: what failed before this attempt succeeded
            state["failed_attempts"] = list(self._failed)
        if self._integration_s is not None:  # the meter's integration, as read back
            state["integration_s"] = self._integration_s
        temperatures = {}
        if isinstance(bench.axes, ReportsServoStatus):
            try:
                temperatures = {n: s.temperature_C for n, s in bench.axes.status().items()}
            except DeviceError as exc:
                log.warning("could not read servo temperatures: %s", exc)
        if step.kind in WHITE_KINDS:
            self._last_white_t = self.stamp_clock.now()
        config_index = int(self.plan.grid_index[step.ordinal]) if step.kind == "sample" else None
        phi_i, theta_i, phi_o, theta_o = config
        self.journal.add(Row(
            seq, step.kind, step.ordinal, config_index,
            phi_i, theta_i, phi_o, theta_o, positions, readings, files, list(c.exposures_s),
            t_start, self.stamp_clock.now(), utc_now(), temperatures, self.calibration_ids, state, run_id))

    def _finished(self, step: Step) -> int | None:
        """Configurations measured once ``step`` is committed (None: a reference, no progress)."""
        return None if step.item is None or step.kind not in ("sample", "segment") else self._covered[step.item + 1]

    def configurations_done(self) -> int:
        """Configurations the journal's committed items passed through (items commit in order)."""
        return self._covered[self.journal.count("sample") + self.journal.count("segment")]

    def _report_progress(self, step: Step, done: int, t0: float) -> None:
        """``progress(finished, total, eta_s)`` after a measuring step; ``done``: the items the
        journal held when this run started."""
        finished, total, done = self._finished(step), len(self.plan), self._covered[done]
        if finished is None or self.progress is None:
            return
        if finished - done >= 3:  # measured from this run's own pace
            eta = (time.monotonic() - t0) / (finished - done) * (total - finished)
        else:  # the planner's estimate until then
            eta = self.plan.estimate.get("total_s", 0.0) * (total - finished) / max(total, 1)
        self.progress(finished, total, eta)

    # -- the run ----------------------------------------------------------------------------------
    def run(self) -> int:
        """Measure everything not yet in the journal; returns the number of steps taken."""
        last, seq, done, last_white_t, whites, darks = self._state()
        self._last_white_t = last_white_t
        self._restore_world(last)
        self._integration_s = set_integration(self.bench.detector, self.campaign)
        if self.bench.light is not None:  # a shutter starts closed: open it, or every sample is dark
            try:
                self.bench.light.on(10.0)
            except DeviceError as exc:
                raise RunFault(f"the light cannot be switched on ({exc}); nothing was measured") from exc
        self.white.prepare(self.bench)
        run_id = self.journal.start_run(self.software_version)
        taken, t0 = 0, time.monotonic()
        status, message = "complete", ""
        with StopSignals() as stop:
            stop.watch(self.bench)
            stop.stopping = False
            try:
                for step in self.steps_from(done, whites, darks):
                    if stop.aborted or stop.requested:  # asked before this step began (while preparing)
                        raise RunInterrupted(f"stopped before {step.kind} {step.ordinal}; run again to resume")
                    self.white.before(self.bench, step)
                    self._attempts(step, seq, run_id, stop)
                    self.white.after(self.bench, step)
                    seq += 1
                    taken += 1
                    if self.progress:
                        self._report_progress(step, done, t0)
                    if stop.requested:
                        raise RunInterrupted(f"stopped after {step.kind} {step.ordinal}; run again to resume")
                self.white.finish(self.bench)
            except (KeyboardInterrupt, MoveAborted):
                status, message = "interrupted", "abandoned the step in flight"
                what = "aborted" if stop.aborted else "interrupted"
                raise RunInterrupted(f"{what}; the step in flight was abandoned; run again to resume") from None
            except RunInterrupted as exc:
                status, message = "interrupted", str(exc)
                raise
            except BaseException as exc:
                status, message = "fault", str(exc)
                raise
            finally:
                stop.stopping = True  # from here a signal aborts and never raises
                # the journal first: whatever happens while parking, it says how the run ended
                self.journal.end_run(run_id, status, message)
                self._make_safe(stop)
        return taken

    def _attempts(self, step: Step, seq: int, run_id: int, stop: StopSignals) -> None:
        """Measure and commit ``step``, with ``retries`` more attempts after a device fault.

        Not retried: a move outside the limits (raised as it is), a torque found off (no
        attempt can move the arm: RunFault at once), and any failure once a stop was asked
        (RunInterrupted: the step is measured again on resume)."""
        self._failed = []  # this step's failed attempts, journalled with its row
        for attempt in range(self.retries + 1):
            try:
                self._do(step, seq, run_id)
                return
            except (LimitError, MoveAborted):
                raise
            except TorqueOff as exc:
                raise RunFault(f"{exc} (at {step.kind} {step.ordinal}, not retried; run again to resume)") from exc
            except DeviceError as exc:
                self._failed.append(str(exc))
                log.warning("%s %d: attempt %d failed: %s", step.kind, step.ordinal, attempt + 1, exc)
                if stop.requested:
                    raise RunInterrupted(f"stopped at {step.kind} {step.ordinal}, whose attempt failed ({exc}); "
                                         "not retried, a stop was asked; run again to resume") from exc
                if attempt == self.retries:
                    raise RunFault(f"{exc} (after {self.retries + 1} attempts at {step.kind} {step.ordinal}; "
                                   "repair and run again to resume)") from exc

    def _make_safe(self, stop: StopSignals) -> None:
        """The arms stopped and the light off, then the arms parked, unless the run was
        aborted (a signal during the park aborts it: the arms stop where they are). Logs,
        never raises: the run's own error matters more."""
        self.bench.safe_stop()
        if stop.aborted:
            return
        try:
            self.bench.axes.park(MOVE_TIMEOUT_S)
        except MoveAborted:
            log.info("parking aborted: the arms were stopped where they were")
            self.bench.safe_stop()
        except Exception as exc:
            log.error("could not park the arms: %s", exc)
