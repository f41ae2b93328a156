"""The fly scan as a device the runner drives: one segment's lifecycle, as ophyd-async's flyer
protocol has it — :meth:`SegmentFlyer.prepare` (check the segment, arm), :meth:`~SegmentFlyer.kickoff`
(the move starts, the positions stream), :meth:`~SegmentFlyer.complete` (the detector's
buffered readings, the stream joined: a :class:`FlyCapture`), :meth:`~SegmentFlyer.stop` (the
arms stopped). The runner (:class:`acquisition.run.runner.Runner`) moves the arms to the
segment's start between prepare and kickoff, so the move to the start goes through its white
strategy and its retries as every move does.

One clock: the axes' position stream and the meter's readings are both on the bench clock,
so a reading's window can be placed on the path. Any axis group with ``start_move`` and
``stream_positions`` and any detector with ``read_buffered`` will do. On any failure — of
either, or an interrupt — the arms are stopped before the error propagates.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.errors import DeviceError
from drivers.guard import path_blocked
from drivers.readback import readback_deadline_s
from drivers.rig import RigConfig
from drivers.roles import BufferedDetector

log = logging.getLogger(__name__)

#: Points of a fly segment's path checked against the soft limits and the collision boxes.
FLY_PATH_SAMPLES = 512
#: Time allowed beyond a segment's own length (its readings, its move) at the loaded-host
#: margin before it is a fault [s] (the floor of drivers.readback.readback_deadline_s).
FLY_MARGIN_S = 30.0


def segment_deadline_s(count: int, interval_s: float, duration_s: float) -> float:
    """Wall-clock seconds a fly segment may take on the bench (the flyer's timeout): its
    readings (``count`` × ``interval_s``) and its move (``duration_s``) at the loaded-host
    margin, floored at :data:`FLY_MARGIN_S` (:func:`drivers.readback.readback_deadline_s`; the
    meter's read-back of its buffer has its own, the driver's)."""
    return readback_deadline_s(count, per_reading_s=interval_s, fixed_s=duration_s, floor_s=FLY_MARGIN_S)


@dataclass(frozen=True)
class FlyCapture:
    """What :meth:`Bench.fly` measured along one segment, all times on the bench clock [s].

    values : readings [A] (or the meter's unit), one per integration window.
    window_start_s : where each reading's window starts (``host_time_s + t_s``).
    integration_s : the window's length; interval_s : the readings' period.
    stream_t_s, stream_deg : per moving joint, the position stream's times and positions.
    started : the :class:`~drivers.dynamixel.bus.StartedMove` (profiles as sent, start time).
    """

    values: Any
    window_start_s: Any
    integration_s: float
    interval_s: float
    stream_t_s: dict
    stream_deg: dict
    started: Any
    unit: str = "A"
    #: Indices of the readings the meter flagged (BufferedReadings.suspect): left out by the reduction.
    suspect: tuple = ()

    def to_json(self) -> dict:
        """The journal's record of the segment (acquisition.run.journal, ``segment`` rows)."""
        s = self.started
        return {"window_start_s": [float(t) for t in self.window_start_s], "integration_s": float(self.integration_s),
                **({"suspect": [int(i) for i in self.suspect]} if self.suspect else {}),
                "interval_s": float(self.interval_s), "unit": self.unit,
                "stream": {k: {"t_s": [float(t) for t in self.stream_t_s[k]],
                               "deg": [float(v) for v in self.stream_deg[k]]} for k in self.stream_t_s},
                "started": {"targets_deg": dict(s.targets_deg), "start_deg": dict(s.start_deg),
                            "velocity_deg_s": dict(s.velocity_deg_s),
                            "acceleration_deg_s2": dict(s.acceleration_deg_s2),
                            "t_start_s": float(s.t_start_s), "predicted_s": float(s.predicted_s)}}


def check_segment(rig: RigConfig, segment: Any) -> None:
    """Refuse a fly segment before anything moves: its ends inside the soft limits, its
    profile within the axes' maxima, and its straight path — not only its ends — inside the
    limits and clear of the rig's collision boxes (:func:`drivers.guard.path_blocked`;
    ValueError naming what)."""
    axis_cfg = rig.axes
    segment.check_limits(rig.limits, {k: a.max_velocity_deg_s for k, a in axis_cfg.items()},
                         {k: a.max_acceleration_deg_s2 for k, a in axis_cfg.items()})
    block = path_blocked(rig, segment.at_fraction(np.linspace(0.0, 1.0, FLY_PATH_SAMPLES)))
    if block is not None:
        what = (f"enters the collision box {block.rule.name!r}" if block.rule is not None
                else f"takes {block.joint} beyond its soft limits")
        raise ValueError(f"fly segment from {dict(segment.start_deg)} to {dict(segment.end_deg)} {what} of "
                         f"{rig.path}; nothing was sent")


class SegmentFlyer:
    """One fly segment on an open bench (module notes). A flyer flies one segment; the runner
    makes one per segment."""

    def __init__(self, bench: Any):
        self.bench = bench
        self._segment: Any = None
        self._thread: threading.Thread | None = None
        self._stream: list = []
        self._failed: list[BaseException] = []
        self._started: Any = None

    def prepare(self, segment: Any, count: int, interval_s: float, timeout_s: float, *,
                integration_s: float | None = None, stream_interval_s: float | None = None) -> None:
        """Check the segment against the rig and the devices against the scan, before anything
        moves (ValueError, DeviceError: one line). ``count`` readings ``interval_s`` apart;
        ``timeout_s`` for the segment's readings and its move; ``integration_s`` the window each
        reading averages over when the meter does not say; ``stream_interval_s`` the position
        stream's period (default half the reading interval)."""
        det, axes = self.bench.detector, self.bench.axes
        if not isinstance(det, BufferedDetector):
            raise DeviceError("detector",
                              f"{type(det).__name__} takes no buffered readings (read_buffered): no fly scan")
        for name in ("start_move", "stream_positions"):
            if not hasattr(axes, name):
                raise DeviceError("axes", f"{type(axes).__name__} has no {name}: no fly scan")
        check_segment(self.bench.rig, segment)
        self._segment, self._count, self._interval_s, self._timeout_s = (
            segment, int(count), float(interval_s), timeout_s)
        self._integration_s = integration_s
        self._period = 0.5 * interval_s if stream_interval_s is None else stream_interval_s

    def kickoff(self) -> None:
        """Start the move along the segment (the arms at its start) and the position stream."""
        seg, axes = self._segment, self.bench.axes
        if seg is None:
            raise RuntimeError("SegmentFlyer.kickoff before prepare")
        moving = list(seg.moving)

        def follow() -> None:
            try:
                for sample in axes.stream_positions(moving, interval_s=self._period, timeout_s=self._timeout_s):
                    self._stream.append(sample)
            except BaseException as exc:  # the meter runs on: stop the arms now, report after the join
                self._failed.append(exc)
                try:
                    axes.stop()
                except Exception as stop_error:
                    log.error("could not stop the arms: %s", stop_error)

        try:
            self._started = axes.start_move({k: float(seg.end_deg[k]) for k in moving}, seg.velocities_deg_s(),
                                            seg.accelerations_deg_s2())
            self._thread = threading.Thread(target=follow, name="fly-positions", daemon=True)
            self._thread.start()
        except BaseException:
            self.stop()
            raise

    def complete(self) -> FlyCapture:
        """The detector's buffered readings (here, in the caller's thread: an interrupt reaches
        it), the stream joined; what was measured along the segment."""
        seg, det = self._segment, self.bench.detector
        try:
            try:
                got = det.read_buffered(self._count, self._interval_s, self._timeout_s)
            finally:
                if self._thread is not None:
                    self._thread.join(self._timeout_s)
            if self._thread is not None and self._thread.is_alive():
                raise DeviceError("axes",
                                  f"the position stream did not end within {self._timeout_s:g} s of the segment")
            if self._failed:
                raise self._failed[0]
        except BaseException:
            self.stop()
            raise
        moving = list(seg.moving)
        t_s: dict[str, list[float]] = {k: [] for k in moving}
        deg: dict[str, list[float]] = {k: [] for k in moving}
        for sample in self._stream:
            times = getattr(sample, "times_s", None) or {}
            for k, v in sample[1].items():
                if k in t_s:
                    t_s[k].append(float(times.get(k, sample[0])))
                    deg[k].append(float(v))
        integration = float(getattr(got, "integration_s", 0.0) or self._integration_s or self._interval_s)
        if getattr(got, "t0_s", None) is not None:  # the driver knows where the first window ends
            starts = got.end_times_s() - integration
        else:
            starts = float(got.host_time_s) + np.asarray(got.t_s, dtype=float)
        suspect = getattr(got, "suspect", None)
        flagged = tuple(int(i) for i in np.flatnonzero(suspect)) if suspect is not None else ()
        if flagged:
            log.warning("fly segment: the meter flagged %d of %d readings (e.g. auto-ranging); the reduction leaves "
                        "them out", len(flagged), len(got.values))
        return FlyCapture(np.asarray(got.values, dtype=float), starts, integration, self._interval_s,
                          {k: np.asarray(v) for k, v in t_s.items()}, {k: np.asarray(v) for k, v in deg.items()},
                          self._started, getattr(got, "unit", "A"), flagged)

    def stop(self) -> None:
        """Stop the arms where they are (logs, never raises: the error that ended the segment
        matters more)."""
        try:
            self.bench.axes.stop()
        except Exception as exc:
            log.error("could not stop the arms: %s", exc)
