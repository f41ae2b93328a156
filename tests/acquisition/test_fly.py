"""Fly scans: the plan on the demo rig, runs on the simulated bench, kills, faults, limits, refusals."""

import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acquisition.campaign import load_campaign, parse_campaign
from acquisition.cli import main
from acquisition.products.export import export_csv
from acquisition.run.journal import Journal
from acquisition.run.runner import RunFault
from acquisition.run.staged import run_campaign
from acquisition.scans.fly import MAX_READINGS, SAMPLE_DEG, path_reasons, plan_fly
from drivers.errors import DeviceError
from drivers.fly import FlySegment
from drivers.rig import load_rig

from ..waiting import wait_until
from .test_runner import committed_rows

DEFAULTS = Path(__file__).resolve().parents[2] / "acquisition" / "defaults"
DEMO_RIG = DEFAULTS / "demo_rig.toml"
FLY = (DEFAULTS / "demo_campaign.toml").read_text().replace('name = "demo-cook-torrance"', 'name = "demo-fly"') \
    + '\n[scan]\nmode = "fly"\n'


@pytest.fixture
def fly_file(tmp_path):
    p = tmp_path / "fly.toml"
    p.write_text(FLY)
    return p


@pytest.fixture(scope="module")
def demo():
    import tomllib

    campaign = parse_campaign(tomllib.loads(FLY), "fly.toml", FLY)
    rig = load_rig(DEMO_RIG)
    return campaign, rig, plan_fly(campaign, rig)


def test_fly_plan_on_the_demo_rig_covers_every_configuration_on_feasible_paths(demo, capsys):
    campaign, rig, fly = demo
    plan = fly.plan
    covered = sorted(c for it in fly.items for c in it.configurations)
    assert covered == list(range(len(plan)))  # every planned configuration once, by a segment or a point
    assert len(fly.segments) >= 20 and len(fly.points) <= 10
    assert fly.interval_s == pytest.approx(0.02 + 0.005)  # the simulated photocell: integration + readout
    for it in fly.items:
        if it.kind == "point":
            continue
        seg = it.segment
        assert seg.velocity_deg_s == pytest.approx(0.5 / 0.02)  # max_smear_deg 0.5 over a 20 ms window
        assert seg.velocity_deg_s <= rig.axes[seg.lead].max_velocity_deg_s
        assert it.count == math.ceil(seg.duration_s / fly.interval_s) + 1 <= MAX_READINGS
        s = np.linspace(0.0, 1.0, int(seg.length_deg / SAMPLE_DEG) + 2)
        assert np.all(path_reasons(rig, seg.at_fraction(s)) == 0)  # feasible along its whole length
        # from one of its configurations to another (the zenith's sign: the plane's fold)
        zs = {round(abs(plan.targets(c)["detector_zenith"]), 6) for c in it.configurations}
        assert len(it.configurations) >= 2
        assert {round(abs(seg.start_deg["detector_zenith"]), 6), round(abs(seg.end_deg["detector_zenith"]), 6)} <= zs
    e = fly.estimate
    assert e["readings"] == fly.readings == sum(it.count for it in fly.items)
    assert e["total_s"] == pytest.approx(e["motion_s"] + e["capture_s"] + e["references_s"])
    assert e["darks"] == plan.estimate["darks"] and e["whites"] >= 2
    ratio = e["stop_and_go_per_configuration_s"] / e["time_per_reading_s"]
    with capsys.disabled():
        print(f"\nfly demo: {len(fly.segments)} segments, {len(fly.points)} points, {fly.readings} readings, "
              f"{e['total_s'] / 3600:.3f} h (stop-and-go {e['stop_and_go_total_s'] / 3600:.3f} h); "
              f"{e['time_per_reading_s'] * 1e3:.1f} ms per reading vs {e['stop_and_go_per_configuration_s']:.2f} s "
              f"per stop-and-go configuration: {ratio:.1f}x")
    assert ratio >= 20


def test_a_speed_profile_makes_a_path_consecutive_segments(demo):
    campaign, rig, fly = demo
    slow = plan_fly(campaign, rig, fly.plan, speed=lambda s: 0.5 if s < 0.5 else 1.0)
    assert len(slow.segments) > len(fly.segments)
    assert {round(s.velocity_deg_s, 6) for s in slow.segments} == {12.5, 25.0}
    assert slow.estimate["fly_s"] > fly.estimate["fly_s"]
    assert sorted(c for it in slow.items for c in it.configurations) == list(range(len(fly.plan)))
    # a factor by where the path runs: slow where the detector is within 30 deg of the normal
    near = plan_fly(campaign, rig, fly.plan,
                    speed=lambda s, path: 0.2 if abs(float(path.at_fraction(s)["detector_zenith"])) < 30 else 1.0)
    assert {round(s.velocity_deg_s, 6) for s in near.segments} == {5.0, 25.0}
    pieces = plan_fly(campaign, rig, fly.plan, speed=[(0.0, 0.25, 1.0), (0.25, 1.0, 0.2)])
    assert {round(s.velocity_deg_s, 6) for s in pieces.segments} == {25.0, 5.0}
    with pytest.raises(ValueError, match="covering"):
        plan_fly(campaign, rig, fly.plan, speed=[(0.0, 0.5, 1.0)])


def test_gonio_plan_prints_the_fly_scan(fly_file, tmp_path, capsys):
    assert main(["plan", str(fly_file), "--rig", str(DEMO_RIG), "--out", str(tmp_path / "p.json")]) == 0
    out = capsys.readouterr().out
    assert "segments" in out and "readings every 25 ms" in out and "time per reading" in out and " h" in out
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["fly"]["segments"] > 0 and doc["fly_plan"]["items"]


def test_cameras_and_detectors_that_do_not_stream_are_refused(fly_file, tmp_path, monkeypatch, capsys):
    import tomllib

    from drivers import detector_timing
    from drivers.rig import parse_rig
    from drivers.roles import DetectorTiming

    text = DEMO_RIG.read_text().replace('[detector]\ndriver = "simulated"', '[detector]\ndriver = "simulated-camera"')
    cam = tmp_path / "cam.toml"
    cam.write_text(text)
    assert main(["run", str(fly_file), "--rig", str(cam), "--out", str(tmp_path / "c"), "--simulate"]) == 2
    err = capsys.readouterr().err
    assert "camera" in err and "stop-and-go" in err and err.count("\n") == 1
    assert not (tmp_path / "c").exists()  # refused before anything is written
    # a photocell that describes itself as not streaming (every real one streams)
    monkeypatch.setitem(detector_timing.TIMED_HERE, "simulated", lambda options: DetectorTiming())
    with pytest.raises(ValueError, match="read_buffered"):
        plan_fly(load_campaign(fly_file), parse_rig(tomllib.loads(DEMO_RIG.read_text()), DEMO_RIG))


def test_gonio_run_then_process_a_fly_folder_agrees_with_stop_and_go(fly_file, tmp_path, capsys):
    from acquisition.reduction.reduce import load_samples
    from drivers.kinematics import directions

    out = tmp_path / "fly"
    assert main(["run", str(fly_file), "--rig", str(DEMO_RIG), "--out", str(out), "--simulate"]) == 0
    assert "255/255 samples" in capsys.readouterr().out
    with Journal.open(out) as j:
        kinds = [r.kind for r in j.rows()]
        segments = list(j.segments())
        assert kinds[:2] == ["dark", "white"] and kinds[-1] == "white"
        for row, rec in segments:  # one row per segment, the stream and the windows with it
            assert len(row.readings[0]) == rec["count"] == len(rec["window_start_s"])
            assert len(rec["stream"]["detector_zenith"]["t_s"]) > 2 and row.config_index is None
    assert main(["status", str(out)]) == 0
    assert "255/255 samples" in capsys.readouterr().out
    assert main(["process", str(out)]) == 0
    assert "samples ->" in capsys.readouterr().out
    sg = tmp_path / "sg"
    run_campaign(load_campaign(DEFAULTS / "demo_campaign.toml"), load_rig(DEMO_RIG), sg, simulate=True)
    a, b = load_samples(sg), load_samples(out)
    assert len(b.t_s) > 20 * len(a.t_s) / 2 and np.all(np.isfinite(b.brdf.sigma[b.brdf.valid]))
    ai, ao, bi, bo = (directions(p, t) for p, t in ((a.phi_i, a.theta_i), (a.phi_o, a.theta_o),
                                                    (b.phi_i, b.theta_i), (b.phi_o, b.theta_o)))
    rel = []
    for k in range(len(a.t_s)):  # the fly reading nearest each stop-and-go configuration
        d = np.degrees(np.arccos(np.clip(bi @ ai[k], -1, 1)) + np.arccos(np.clip(bo @ ao[k], -1, 1)))
        j = int(np.argmin(d))
        assert d[j] < 0.35  # readings 0.625 deg apart at most along the path
        rel.append(b.brdf.f_r[j] / a.brdf.f_r[k] - 1.0)
    rel = np.abs(rel)
    # against the truth at each reading's own configuration: the sample's Cook-Torrance
    # averaged over the aperture, as the simulated photocell sees it
    from simulator.photocell import aperture_integral
    from simulator.sample import sample_from_table

    rig = load_rig(DEMO_RIG)
    g = rig.geometry
    truth = aperture_integral(sample_from_table(rig.sample, rig.path).model, bi, bo,
                              g.detector_half_angle_rad) / g.detector_solid_angle_sr
    z = (b.brdf.f_r - truth) / b.brdf.sigma
    off = np.abs(b.brdf.f_r / truth - 1.0)
    with capsys.disabled():
        print(f"\nfly vs stop-and-go at the nearest reading: median {np.median(rel):.2e}, max {rel.max():.2e}; "
              f"fly vs truth: median {np.median(off):.2e}, max {off.max():.2e}, (f - truth)/sigma: std {np.std(z):.2f}, "
              f"99th percentile {np.percentile(np.abs(z), 99):.2f}")
    # the noise is ~1e-4; the rest is the lobe's gradient over the distance to the nearest reading
    assert np.median(rel) < 1e-3 and rel.max() < 1e-2
    # desmeared, each reading is its configuration's value within its (estimated) noise
    assert off.max() < 1e-3 and 0.8 < np.std(z) < 1.2 and np.percentile(np.abs(z), 99) < 3.5 and np.abs(z).max() < 8


def test_sigkill_mid_segment_then_resume_reads_the_same(fly_file, tmp_path):
    ref = tmp_path / "ref"
    assert main(["run", str(fly_file), "--rig", str(DEMO_RIG), "--out", str(ref), "--simulate"]) == 0
    with Journal.open(ref) as j:
        rows = list(j.rows())
    hardware_s = rows[-1].t_end_s
    out = tmp_path / "killed"
    rng = np.random.default_rng(3)
    cmd = [sys.executable, "-m", "acquisition.cli", "run", str(fly_file), "--rig", str(DEMO_RIG), "--out", str(out),
           "--simulate", "--speed", f"{hardware_s / 3.0:.6g}"]
    kills = before_segment = 0
    while True:  # killed once the journal has grown by 1-6 rows, mostly while a segment streams
        before = committed_rows(out)
        target = before + int(rng.integers(1, 7))
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_until(lambda: proc.poll() is not None or committed_rows(out) >= target,
                       f"run {kills + 1} to commit row {target} or finish")
        finally:
            proc.kill()
            proc.wait()
        if proc.returncode != -signal.SIGKILL:
            assert proc.returncode == 0
            break
        kills += 1
        now = committed_rows(out)
        before_segment += now < len(rows) and rows[now].kind == "segment"  # killed on its way or streaming
    assert kills >= 5 and before_segment >= 3
    with Journal.open(out) as j:
        got = list(j.rows())
    assert [r.kind for r in got] == [r.kind for r in rows]
    for a, b in zip(rows, got):
        assert (a.readings, a.joints, a.t_start_s, a.t_end_s) == (b.readings, b.joints, b.t_start_s, b.t_end_s)
        assert a.device_state.get("fly") == b.device_state.get("fly")
    export_csv(out, tmp_path / "k.csv")
    export_csv(ref, tmp_path / "r.csv")
    killed, whole = ((tmp_path / n).read_text().splitlines() for n in ("k.csv", "r.csv"))
    wall = killed[0].split(",").index("time_utc")  # the runs ran at other times: all else is the same

    def without_wall(lines):
        return [",".join(cell for i, cell in enumerate(line.split(",")) if i != wall) for line in lines]

    assert without_wall(killed) == without_wall(whole)


class _Spy:
    """Wraps the bench's axes: records stops, start_moves and move targets."""

    def __init__(self, axes):
        self._axes, self.stops, self.starts, self.moves = axes, 0, [], []

    def __getattr__(self, name):
        return getattr(self._axes, name)

    def stop(self, timeout_s=1.0):
        self.stops += 1
        return self._axes.stop(timeout_s)

    def start_move(self, *args, **kwargs):
        self.starts.append(args[0])
        return self._axes.start_move(*args, **kwargs)

    def move(self, targets, timeout_s):
        self.moves.append(dict(targets))
        return self._axes.move(targets, timeout_s)


def _fly_runner(demo, folder, bench, **kwargs):
    from dataclasses import replace

    from acquisition.run.folder import open_folder
    from acquisition.run.runner import Runner
    from acquisition.scans.fly import fly_in_journal

    campaign, rig, fly = demo
    journal, plan = open_folder(folder, campaign, rig, replace(fly.plan, estimate=fly.estimate), simulate=True)
    fly = fly_in_journal(journal, replace(fly, plan=plan))
    return journal, Runner(fly.plan, bench, journal, fly=fly, **kwargs)


def test_a_fault_mid_segment_stops_the_arms_switches_off_and_resumes(demo, tmp_path, monkeypatch):
    from acquisition.run.bench import open_bench
    from simulator.devices import SimulatedPhotocell

    campaign, rig, fly = demo
    calls = {"n": 0}
    real = SimulatedPhotocell.read_buffered

    def failing(self, count, interval_s, timeout_s=None):
        calls["n"] += 1
        if calls["n"] == 3:  # the third segment: the meter fails while the arms move
            raise DeviceError("detector photocell", "buffer overrun (simulated fault)")
        return real(self, count, interval_s, timeout_s)

    monkeypatch.setattr(SimulatedPhotocell, "read_buffered", failing)
    folder = tmp_path / "f"
    with open_bench(rig, simulate=True) as bench:
        bench.axes = spy = _Spy(bench.axes)
        journal, runner = _fly_runner(demo, folder, bench, retries=0)
        with journal:
            with pytest.raises(RunFault, match="buffer overrun"):
                runner.run()
            assert spy.stops >= 2  # by Bench.fly at the failure, and by the runner's safe stop
            assert not bench.world.light_on
            assert journal.runs()[-1]["status"] == "fault"
            assert journal.count("segment") == 2
    monkeypatch.setattr(SimulatedPhotocell, "read_buffered", real)
    seen = []
    result = run_campaign(campaign, rig, folder, simulate=True, progress=lambda done, total, eta: seen.append((done, total)))
    assert result.samples_done == result.samples_planned
    assert seen[-1] == (255, 255) and [d for d, _ in seen] == sorted(d for d, _ in seen) and seen[0][0] > 0
    ref = tmp_path / "ref"
    run_campaign(campaign, rig, ref, simulate=True)
    with Journal.open(folder) as j, Journal.open(ref) as k:
        assert [r.readings for r in j.rows("segment")] == [r.readings for r in k.rows("segment")]


def test_a_segment_outside_the_soft_limits_is_refused_before_anything_moves(demo, tmp_path):
    from dataclasses import replace

    from acquisition.run.bench import open_bench

    campaign, rig, fly = demo
    k = next(i for i, it in enumerate(fly.items) if it.kind == "segment")
    seg = fly.items[k].segment
    bad = FlySegment(dict(seg.start_deg), {**seg.end_deg, "detector_zenith": 95.0}, seg.velocity_deg_s,
                     seg.acceleration_deg_s2)
    with open_bench(rig, simulate=True) as bench:
        bench.axes = spy = _Spy(bench.axes)
        with pytest.raises(ValueError, match="detector_zenith end 95 deg is outside the soft limits"):
            bench.fly(bad, 10, fly.interval_s, 60.0)
        assert spy.starts == [] and spy.moves == []
        items = list(fly.items)
        items[k] = replace(items[k], segment=bad)
        journal, runner = _fly_runner(demo, tmp_path / "f", bench)
        runner.fly = replace(runner.fly, items=items)
        with journal, pytest.raises(ValueError, match="outside the soft limits"):
            runner.run()
        assert spy.starts == [it.segment.end_deg and {n: it.segment.end_deg[n] for n in it.segment.moving}
                              for it in items[:k] if it.kind == "segment"]
        lo, hi = rig.limits["detector_zenith"]
        assert all(lo <= m.get("detector_zenith", 0.0) <= hi for m in spy.moves)
        assert not bench.world.light_on


class _FakeBus:
    """One bus's share of the axes: records its start_move, streams two samples."""

    def __init__(self, names, t0):
        self.axes = {n: None for n in names}
        self.t0, self.started, self.stopped = t0, None, 0

    def check(self, targets):
        pass

    def start_move(self, targets, velocity, acceleration):
        from drivers.dynamixel.bus import StartedMove

        self.started = (dict(targets), velocity, acceleration)
        return StartedMove(dict(targets), {n: 0.0 for n in targets}, dict(velocity), dict(acceleration), self.t0, 2.0)

    def stream_positions(self, axes, **kwargs):
        from drivers.dynamixel.bus import PositionSample

        for t in (self.t0 + 0.5, self.t0 + 2.0):
            yield PositionSample(t, {n: t for n in axes}, {n: False for n in axes}, {n: (t, t) for n in axes})

    def stop(self, timeout_s=1.0):
        self.stopped += 1


def test_combined_axes_start_each_bus_part_and_merge_their_streams():
    from acquisition.run.bench import CombinedAxes

    a, b = _FakeBus(["light_zenith"], 10.0), _FakeBus(["detector_zenith"], 10.25)
    axes = CombinedAxes([a, b])
    seg = FlySegment({"light_zenith": 0.0, "detector_zenith": 0.0}, {"light_zenith": 10.0, "detector_zenith": 20.0},
                     20.0, 40.0)
    started = axes.start_move({k: seg.end_deg[k] for k in seg.moving}, seg.velocities_deg_s(), seg.accelerations_deg_s2())
    assert a.started[1] == {"light_zenith": 10.0} and b.started[1] == {"detector_zenith": 20.0}
    assert started.t_start_s == 10.0 and started.predicted_s == pytest.approx(2.25)
    assert started.targets_deg == {"light_zenith": 10.0, "detector_zenith": 20.0}
    samples = list(axes.stream_positions(["light_zenith", "detector_zenith"], interval_s=0.01))
    assert [s.t_s for s in samples] == [10.5, 10.75, 12.0, 12.25]
    assert set(samples[0].positions_deg) == {"light_zenith"} and set(samples[1].positions_deg) == {"detector_zenith"}


def test_readings_whose_centre_is_shadowed_are_dropped_counted_and_logged(fly_file, tmp_path, monkeypatch, caplog):
    import acquisition.scans.fly as fly_module
    from acquisition.reduction.reduce import load_samples
    from drivers.kinematics import REASONS

    out = tmp_path / "fly"
    run_campaign(load_campaign(fly_file), load_rig(DEMO_RIG), out, simulate=True)
    whole = load_samples(out)
    real = fly_module.path_reasons

    def shadow_low(rig, joints):  # as if the detector shadowed the light below 10 deg of zenith joint
        reason = real(rig, joints)
        return np.where(np.abs(joints["detector_zenith"]) < 10.0, REASONS.index("occlusion"), reason).astype(np.int8)

    monkeypatch.setattr(fly_module, "path_reasons", shadow_low)
    with caplog.at_level("WARNING"):
        cut = load_samples(out)
    n = len(whole.t_s) - len(cut.t_s)
    assert n > 0 and f"{n} fly reading(s) dropped" in caplog.text and f"occlusion {n}" in caplog.text


def test_a_slow_path_is_split_at_the_meter_buffer_and_a_turntable_rig_flies_too(tmp_path):
    import tomllib

    from drivers.rig import parse_rig

    from .test_reduce_pixels_pose_rotating import TURNTABLE

    slow = FLY.replace('mode = "fly"', 'mode = "fly"\nvelocity_deg_s = 0.5')
    campaign = parse_campaign(tomllib.loads(slow), "slow.toml", slow)
    rig = load_rig(DEMO_RIG)
    fly = plan_fly(campaign, rig)
    assert max(it.count for it in fly.items) <= MAX_READINGS
    whole = [it for it in fly.items if it.kind == "segment"]
    # consecutive pieces of one path: each starts where the one before it ended
    assert any(a.segment.end_deg == b.segment.start_deg for a, b in zip(whole[:-1], whole[1:]))
    assert sorted(c for it in fly.items for c in it.configurations) == list(range(len(fly.plan)))

    text = TURNTABLE.replace('driver = "simulated-camera"\nwidth = 64\nheight = 48', 'driver = "simulated"') + \
        '[sample]\nmodel = "CookTorrance"\nkd = 0.25\nks = 0.6\nroughness = 0.25\nior = 1.5\ngeometry = "smith"\nseed = 1\n'
    turntable = parse_rig(tomllib.loads(text), "turntable.toml")
    small = FLY.replace("resolution = 8", "resolution = 4")
    c = parse_campaign(tomllib.loads(small), "small.toml", small)
    fly = plan_fly(c, turntable)
    assert fly.segments and all("sample_rotation" not in s.moving for s in fly.segments)
    result = run_campaign(c, turntable, tmp_path / "t", simulate=True)
    assert result.samples_done == result.samples_planned == len(fly.plan)


def test_a_segment_through_a_collision_box_is_refused_before_anything_is_sent(demo, tmp_path):
    from dataclasses import replace

    from acquisition.run.bench import open_bench
    from drivers.rig_geometry import CollisionRule

    campaign, rig, fly = demo
    seg = next(it.segment for it in fly.items if it.kind == "segment")
    z0, z1 = sorted((seg.start_deg["detector_zenith"], seg.end_deg["detector_zenith"]))
    box = CollisionRule("mid-path", {"detector_zenith": (0.5 * (z0 + z1) - 0.01, 0.5 * (z0 + z1) + 0.01)})
    boxed = replace(rig, geometry=replace(rig.geometry, collisions=(box,)))
    with open_bench(rig, simulate=True) as bench:
        bench.rig = boxed  # the box between the segment's ends, where neither end is
        bench.axes = spy = _Spy(bench.axes)
        with pytest.raises(ValueError, match="enters the collision box 'mid-path'"):
            bench.fly(seg, 10, fly.interval_s, 60.0)
        assert spy.starts == []
        # the runner asks before it moves the arms even to the segment's start
        from acquisition.run.runner import Step

        k = next(i for i, it in enumerate(fly.items) if it.kind == "segment")
        journal, runner = _fly_runner(demo, tmp_path / "boxed", bench)
        with journal, pytest.raises(ValueError, match="enters the collision box 'mid-path'"):
            runner._do(Step("segment", fly.items[k].ordinal, k), 0, 0)
        assert spy.moves == [] and spy.starts == []
