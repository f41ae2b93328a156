"""The fly runner: a fly plan on a bench, one journal transaction per segment, resumable.

The steps are the fly plan's items (:mod:`acquisition.scans.fly`) in order, with the references
scheduled as the stop-and-go runner schedules them: a dark before the first item and before
each item with which the configurations measured pass another multiple of ``dark_every``
(:func:`acquisition.scans.fly.dark_before`), a white (or drift) reference at the start, whenever
``white_every_s`` of hardware time has passed, and at the end — the same white strategies
(:mod:`acquisition.run.white`), the same retries, Ctrl-C/SIGTERM handling, parking and light off
(:class:`~acquisition.run.runner.Runner`, of which :class:`FlyRunner` is a subclass).

A point is a stop-and-go ``sample`` row. A segment is one ``segment`` row (one transaction;
:mod:`acquisition.run.journal`): the arms go to its start (the soft limits checked first), then
:meth:`acquisition.run.bench.Bench.fly` runs it — on any failure the arms are stopped, and the
run stops as the stop-and-go runner's does (light off, parked, resumable). A kill mid-segment
leaves no row for it: the run resumes at that segment and flies it again from its start (the
simulated photocell's noise is keyed by the segment, so it reads what it would have).

Row references (``ordinal``) count fly items: a reference's ordinal is the item it precedes;
a point's is its plan position, as in stop-and-go; a segment's is its index among the plan's
segments. The fly plan's items are kept in the journal's meta (``fly_plan``), so a resumed
run flies exactly the segments it started with.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Container

from acquisition.run.journal import FLY_PLAN_META, Journal
from acquisition.run.runner import Runner, Step
from acquisition.run.schedule import DARK, ITEM, MOVE_TIMEOUT_S
from acquisition.scans.fly import FlyPlan, dark_before
from drivers.readback import readback_deadline_s

log = logging.getLogger(__name__)

#: Time allowed beyond a segment's own length (its readings, its move) at the loaded-host
#: margin before it is a fault [s] (the floor of drivers.readback.readback_deadline_s).
FLY_MARGIN_S = 30.0


def segment_deadline_s(count: int, interval_s: float, duration_s: float) -> float:
    """Wall-clock seconds a fly segment may take on the bench (:meth:`~acquisition.run.bench.Bench.fly`'s
    timeout): its readings (``count`` × ``interval_s``) and its move (``duration_s``) at the
    loaded-host margin, floored at :data:`FLY_MARGIN_S` (:func:`drivers.readback.readback_deadline_s`;
    the meter's read-back of its buffer has its own, the driver's)."""
    return readback_deadline_s(count, per_reading_s=interval_s, fixed_s=duration_s, floor_s=FLY_MARGIN_S)


class FlyRunner(Runner):
    """Runs a :class:`~acquisition.scans.fly.FlyPlan` on an open bench (module notes); the keyword
    arguments are :class:`~acquisition.run.runner.Runner`'s."""

    def __init__(self, fly: FlyPlan, bench, journal: Journal, **kwargs):
        super().__init__(fly.plan, bench, journal, **kwargs)
        self.fly = fly
        self._dark_items = dark_before(self.campaign, fly.rig, fly.items)
        self._covered = [0]  # configurations measured before each item
        for it in fly.items:
            self._covered.append(self._covered[-1] + len(it.configurations))

    def _state(self):
        last, seq, _, last_white_t, whites, darks = super()._state()
        done = self.journal.count("sample") + self.journal.count("segment")  # items commit in order
        return last, seq, done, last_white_t, whites, darks

    def _items(self) -> tuple[int, Container[int]]:
        return len(self.fly.items), self._dark_items

    def _step(self, kind: str, i: int) -> Step:
        if kind != ITEM:
            return Step("dark" if kind == DARK else self.white.kind, i, i)
        it = self.fly.items[i]
        return Step("sample" if it.kind == "point" else "segment", it.ordinal, i)

    def _do(self, step: Step, seq: int, run_id: int) -> None:
        if step.kind != "segment":
            return super()._do(step, seq, run_id)
        t_start = self.stamp_clock.now()
        assert step.item is not None  # steps_from gives every segment step its item
        item = self.fly.items[step.item]
        seg, rig, bench = item.flown_segment, self.fly.rig, self.bench
        bench.check_fly(seg)  # before anything moves, even to the segment's start
        bench.axes.move(self.white.targets(dict(seg.start_deg), "sample"), MOVE_TIMEOUT_S)
        timeout = segment_deadline_s(item.count, self.fly.interval_s, seg.duration_s)
        got = bench.fly(seg, item.count, self.fly.interval_s, timeout,
                        integration_s=self._integration_s or self.fly.integration_s)
        from drivers.kinematics import joints_to_angles

        config = tuple(float(v) for v in joints_to_angles(rig.kinematics, dict(seg.start_deg)))
        record = {"item": step.item, "segment": seg.to_json(), "configurations": list(item.configurations),
                  "count": item.count, **got.to_json()}
        self._commit(step, seq, run_id, t_start, config, bench.axes.positions_deg(), [[float(v) for v in got.values]],
                     [], extra_state={"fly": record})

    def _finished(self, step: Step) -> int | None:
        return None if step.item is None or step.kind not in ("sample", "segment") else self._covered[step.item + 1]

    def _report_progress(self, step: Step, done: int, t0: float) -> None:
        super()._report_progress(step, self._covered[done], t0)

    def configurations_done(self) -> int:
        """Configurations the journal's committed items passed through (items commit in order)."""
        return self._covered[self.journal.count("sample") + self.journal.count("segment")]


def fly_in_journal(journal: Journal, fly: FlyPlan) -> FlyPlan:
    """The fly plan a resumed journal recorded, or this one recorded now."""
    meta = journal.meta()
    if FLY_PLAN_META in meta:
        return fly.with_items(json.loads(meta[FLY_PLAN_META]))
    journal.set_meta(FLY_PLAN_META, json.dumps(fly.to_json()))
    return fly
