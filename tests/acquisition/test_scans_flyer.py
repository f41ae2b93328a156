"""acquisition.scans.flyer on the simulated bench: a segment's lifecycle (prepare, kickoff,
complete) gives its readings on the bench clock with the position stream of its moving joints;
a segment is refused before anything moves (soft limits at its ends and along its path, the
axes' maxima, collision boxes, a detector that cannot stream); on any failure the arms are
stopped before the error propagates; its deadline. (Through the real drivers: test_fly_emulated.py,
test_fly_loaded.py; in a run: test_fly.py.)"""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.run.bench import open_bench
from acquisition.run.journal import FLY_RECORD_KEYS
from acquisition.scans.fly import plan_fly
from acquisition.scans.flyer import FLY_MARGIN_S, FlyCapture, SegmentFlyer, check_segment, segment_deadline_s
from drivers.errors import DeviceError
from drivers.fly import FlySegment
from drivers.readback import LOADED_HOST_FACTOR
from drivers.rig import load_rig, parse_rig
from drivers.rig_geometry import CollisionRule

from ..numerics import EPS64
from .test_camera_campaign import camera_rig_text
from .test_fly import DEMO_RIG, FLY


class Spy:
    """The bench's axes, counting their stops."""

    def __init__(self, axes):
        self._axes, self.stops, self.starts = axes, 0, []

    def __getattr__(self, name):
        return getattr(self._axes, name)

    def stop(self, timeout_s=1.0):
        self.stops += 1
        return self._axes.stop(timeout_s)

    def start_move(self, *args, **kwargs):
        self.starts.append(args[0])
        return self._axes.start_move(*args, **kwargs)


@pytest.fixture(scope="module")
def demo():
    campaign = parse_campaign(tomllib.loads(FLY), "fly.toml", FLY)
    rig = load_rig(DEMO_RIG)
    fly = plan_fly(campaign, rig)
    item = next(it for it in fly.items if it.kind == "segment")
    return rig, fly, item


def flown(bench, item, interval_s):
    bench.axes.move(dict(item.segment.start_deg), 60.0)
    flyer = SegmentFlyer(bench)
    flyer.prepare(item.segment, item.count, interval_s, segment_deadline_s(item.count, interval_s, item.segment.duration_s))
    flyer.kickoff()
    return flyer.complete()


def test_a_segment_flown_gives_its_readings_and_its_joints_stream_on_one_clock(demo):
    rig, fly, item = demo
    seg = item.segment
    with open_bench(rig, simulate=True) as bench:
        bench.light.on()
        got = flown(bench, item, fly.interval_s)
        end = bench.axes.positions_deg()
    assert isinstance(got, FlyCapture) and len(got.values) == len(got.window_start_s) == item.count
    assert np.all(np.diff(got.window_start_s) > 0) and np.all(np.asarray(got.values) > 0) and got.unit == "A"
    assert got.interval_s == fly.interval_s and 0 < got.integration_s <= fly.interval_s
    assert set(got.stream_t_s) == set(got.stream_deg) == set(seg.moving)
    for k in seg.moving:
        t, deg = got.stream_t_s[k], got.stream_deg[k]
        assert len(t) == len(deg) >= 2 and np.all(np.diff(t) >= 0)
        assert min(deg) >= min(seg.start_deg[k], seg.end_deg[k]) - 1e-6
        assert max(deg) <= max(seg.start_deg[k], seg.end_deg[k]) + 1e-6
        assert end[k] == pytest.approx(seg.end_deg[k], abs=rig.axes[k].tolerance_deg)  # arrived
    # the readings' windows lie within the move, on the same clock as the stream
    t0 = min(got.stream_t_s[k][0] for k in seg.moving)
    assert got.window_start_s[0] >= got.started.t_start_s - fly.interval_s and got.window_start_s[0] <= t0 + seg.duration_s
    assert got.started.targets_deg == {k: seg.end_deg[k] for k in seg.moving}
    record = got.to_json()
    assert set(record) | {"item", "segment", "configurations", "count"} == set(FLY_RECORD_KEYS)
    assert record["window_start_s"] == [float(t) for t in got.window_start_s] and "suspect" not in record


def test_a_segment_is_refused_before_anything_moves(demo):
    rig, fly, item = demo
    seg = item.segment
    outside = FlySegment(dict(seg.start_deg), {**seg.end_deg, "detector_zenith": 95.0}, seg.velocity_deg_s,
                         seg.acceleration_deg_s2)
    with pytest.raises(ValueError, match=r"^fly segment: detector_zenith end 95 deg is outside the soft limits"):
        check_segment(rig, outside)
    fast = FlySegment(dict(seg.start_deg), dict(seg.end_deg), 10 * max(a.max_velocity_deg_s for a in rig.axes.values()),
                      seg.acceleration_deg_s2)
    with pytest.raises(ValueError, match=r"exceeds the axis maximum"):
        check_segment(rig, fast)
    k = seg.moving[0]
    middle = 0.5 * (seg.start_deg[k] + seg.end_deg[k])
    boxed = replace(rig, geometry=replace(rig.geometry, collisions=(CollisionRule("mid-path", {k: (middle - 0.01, middle + 0.01)}),)))
    with pytest.raises(ValueError) as e:
        check_segment(boxed, seg)  # both ends clear: the path between them is not
    assert str(e.value).endswith(f"enters the collision box 'mid-path' of {rig.path}; nothing was sent")
    check_segment(rig, seg)  # the planned one passes
    with open_bench(rig, simulate=True) as bench:
        bench.axes = spy = Spy(bench.axes)
        with pytest.raises(ValueError, match="outside the soft limits"):
            SegmentFlyer(bench).prepare(outside, 10, fly.interval_s, 60.0)
        with pytest.raises(RuntimeError, match="kickoff before prepare"):
            SegmentFlyer(bench).kickoff()
        assert spy.starts == [] and spy.stops == 0


def test_a_detector_that_cannot_stream_is_refused(demo):
    _, fly, item = demo
    camera = parse_rig(tomllib.loads(camera_rig_text()), "camera.toml")
    with open_bench(camera, simulate=True) as bench:
        with pytest.raises(DeviceError, match="takes no buffered readings \\(read_buffered\\): no fly scan"):
            SegmentFlyer(bench).prepare(item.segment, 10, fly.interval_s, 60.0)


def test_a_failing_meter_stops_the_arms_before_its_error_propagates(demo, monkeypatch):
    from simulator.devices import SimulatedPhotocell

    rig, fly, item = demo

    def overrun(self, count, interval_s, timeout_s=None):
        raise DeviceError("detector photocell", "buffer overrun (simulated fault)")

    monkeypatch.setattr(SimulatedPhotocell, "read_buffered", overrun)
    with open_bench(rig, simulate=True) as bench:
        bench.light.on()
        bench.axes = spy = Spy(bench.axes)
        with pytest.raises(DeviceError, match="buffer overrun"):
            flown(bench, item, fly.interval_s)
        assert spy.stops >= 1 and len(spy.starts) == 1  # started, then stopped where it was


def test_a_segments_deadline_is_its_readings_and_move_at_the_loaded_host_margin():
    assert segment_deadline_s(0, 0.05, 0.0) == FLY_MARGIN_S
    for count, interval, duration in ((10, 0.025, 1.5), (290, 0.05, 14.0), (2000, 0.1, 250.0)):
        got = segment_deadline_s(count, interval, duration)
        assert got == pytest.approx(LOADED_HOST_FACTOR * (count * interval + duration) + FLY_MARGIN_S, rel=4 * EPS64)
