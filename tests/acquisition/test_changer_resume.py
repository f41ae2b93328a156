"""A sample-changer campaign killed right after a white reference resumes row for row.

Through the real drivers on the wire-level emulated bench (helpers of
:mod:`tests.acquisition.test_white_reference`): the campaign is run once uninterrupted, and
once on a fresh emulated bench stopped right after its n-th white row is committed, then run
again on the same folder. The emulator's readings depend only on the configuration the servos
reached and the repeat index (:class:`simulator.devices.SimulatedPhotocell`, no lamp drift),
so the two journals must hold the same rows and the same readings; only the hardware times
differ (the interruption parks the arms and the resumed run comes back from the park), which
moves the time-interpolated dark a little within the darks' own spread.
"""

import signal
import tomllib

import numpy as np
import pytest

from acquisition.campaign import parse_campaign
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.runner import RunInterrupted
from acquisition.run.staged import run_campaign
from simulator.clock import VirtualClock
from simulator.emulators.bench import EmulatedBench

from ..numerics import EPS64, assert_within
from .test_white_reference import CAMPAIGN, LAMBERT, rig, run_emulated

#: The white cadence made short enough for whites in mid-run (at 30 s, as in
#: test_white_reference, there are only the first and the last): whites before samples 0, 5
#: and 10, and at the end.
WHITE_EVERY_S = 10


def changer_campaign():
    text = CAMPAIGN.replace("white_every_s = 30", f"white_every_s = {WHITE_EVERY_S}") + 'white_mode = "changer"\n'
    assert text != CAMPAIGN + 'white_mode = "changer"\n'  # the cadence really replaced
    return parse_campaign(tomllib.loads(text), "c.toml", text)


def killed_after_white(monkeypatch, n: int, how: str):
    """Make the n-th committed white row (1-based) the last thing a run does: a Ctrl-C
    (SIGINT: the runner stops after the step) or an abandoning KeyboardInterrupt, right after
    the row's commit. Returns a function that disarms it."""
    original = Journal.add
    state = {"whites": 0, "armed": True}

    def add(self, row):
        original(self, row)
        if row.kind == "white" and state["armed"]:
            state["whites"] += 1
            if state["whites"] == n:
                state["armed"] = False
                if how == "ctrl-c":
                    signal.raise_signal(signal.SIGINT)
                else:
                    raise KeyboardInterrupt(f"killed after white row {n}")

    monkeypatch.setattr(Journal, "add", add)
    return lambda: monkeypatch.setattr(Journal, "add", original)


def record_readings(bench):
    """Wrap the meter's input: every conversion that reads the input, with its clock time,
    the changer's position and the arms' configuration as the emulated servos stand."""
    log = []
    original = bench.detector.reading_source
    world = bench._photocell.world  # the emulated world the photocell looks at

    def reading(now_s):
        value = original(now_s)  # updates the world's joints from the servos
        log.append((now_s, world.joints["sample_changer"], world.configuration_deg()))
        return value

    bench.detector.reading_source = reading
    return log


def readings_of(row, log):
    return [(changer, config) for t, changer, config in log if row.t_start_s <= t <= row.t_end_s]


def same_direction(config, row) -> bool:
    """The arms' configuration at the row's angles, to the servos' resolution (0.088 deg a
    tick, half that on the geared light zenith) and the axes' tolerance (0.2 deg)."""
    got = np.asarray(config, dtype=float)
    want = np.array([row.phi_i, row.theta_i, row.phi_o, row.theta_o], dtype=float)
    d = np.abs(got - want)
    d[[0, 2]] = np.abs((got[[0, 2]] - want[[0, 2]] + 180.0) % 360.0 - 180.0)  # azimuths modulo 360
    return bool(np.all(d <= 0.25))


def f_r_bound(samples, folder, campaign):
    """How far the time-interpolated dark can move f_r between two runs with the same
    readings at other times: the dark D(t), subtracted from the sample and from the white
    alike, is a convex combination of the dark references' means (linear interpolation), so
    lies in [D_min, D_max]; f_r = ρ cos θ_w / (π cos θ_i) · (S − D) / (W − D) is monotone in D,
    so the two differ by at most its spread over that interval, plus the rounding of a few
    float64 operations."""
    with Journal.open(folder) as j:
        rows = list(j.rows())
    mean = {x.seq: np.mean(np.ravel(x.readings)) for x in rows}
    darks = [mean[x.seq] for x in rows if x.kind == "dark"]
    whites = [mean[x.seq] for x in rows if x.kind == "white"]
    assert np.ptp(whites) == 0  # every white reads alike here: W needs no interpolation
    white = whites[0]
    s = np.array([mean[x.seq] for x in rows if x.kind == "sample"])
    theta_w = next(x.theta_i for x in rows if x.kind == "white")
    k = campaign.white_reflectance / np.pi * np.cos(np.radians(theta_w)) / np.cos(np.radians(samples.theta_i))

    def f(dark):
        return k * (s - dark) / (white - dark)

    return np.abs(f(min(darks)) - f(max(darks))) + 16 * EPS64 * np.abs(samples.brdf.f_r)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("uninterrupted") / "run"
    result, parked = run_emulated(rig(LAMBERT), changer_campaign(), folder)
    with Journal.open(folder) as j:
        rows = list(j.rows())
    return folder, result, rows


def key(row):
    return row.kind, row.ordinal, (row.phi_i, row.theta_i, row.phi_o, row.theta_o)


@pytest.mark.parametrize("how", ["ctrl-c", "abandoned"])
@pytest.mark.parametrize("white", [1, 2, 4], ids=["first-white", "second-white", "last-white"])
def test_changer_run_killed_after_a_white_resumes_row_for_row(white, how, uninterrupted, tmp_path, monkeypatch):
    ref_folder, ref_result, ref_rows = uninterrupted
    ref_whites = [r for r in ref_rows if r.kind == "white"]
    assert len(ref_whites) == 4 and ref_whites[1].ordinal not in (0, ref_result.samples_planned)  # one mid-run
    r = rig(LAMBERT)
    c = changer_campaign()
    changer = r.changer
    folder = tmp_path / "run"
    clock = VirtualClock()
    with EmulatedBench(r, clock=clock) as bench:
        log = record_readings(bench)
        disarm = killed_after_white(monkeypatch, white, how)
        with pytest.raises(RunInterrupted) as stopped:
            run_campaign(c, bench.rig, folder, clock=clock)
        disarm()
        killed_at = ref_whites[white - 1]
        if how == "ctrl-c":
            assert f"stopped after white {killed_at.ordinal}" in str(stopped.value)
        with Journal.open(folder) as j:
            before = list(j.rows())
            runs = j.runs()
        assert key(before[-1]) == key(killed_at)  # the white was the last row committed
        assert [key(x) for x in before] == [key(x) for x in ref_rows[:len(before)]]
        assert [x["status"] for x in runs] == ["interrupted"]
        assert abs(bench.joints_deg()["sample_changer"] - changer.sample_deg) <= 0.2  # the sample back in the beam

        result = run_campaign(c, bench.rig, folder, clock=clock)
        parked = bench.joints_deg()

    assert result.samples_done == result.samples_planned == ref_result.samples_planned
    assert result.steps_taken == len(ref_rows) - len(before)
    with Journal.open(folder) as j:
        rows = list(j.rows())
        runs = j.runs()
    assert [x["status"] for x in runs] == ["interrupted", "complete"]
    # the same sequence of rows, each sample once, the same readings row for row
    assert [key(x) for x in rows] == [key(x) for x in ref_rows]
    assert [x.seq for x in rows] == list(range(len(rows)))
    assert sorted(x.ordinal for x in rows if x.kind == "sample") == list(range(result.samples_planned))
    assert [x.readings for x in rows] == [x.readings for x in ref_rows]
    assert [x.run_id for x in rows] == [1] * len(before) + [2] * (len(rows) - len(before))

    # where the changer stood: the journal's white and sample rows say so themselves...
    for w in (x for x in rows if x.kind in ("white", "sample")):
        want = changer.white_deg if w.kind == "white" else changer.sample_deg
        assert abs(w.joints["sample_changer"] - want) <= 0.2, w
    # ...and the emulated servo, at every conversion of every row (darks included): the
    # standard for a white, the sample for everything else
    n = len(c.exposures_s) * c.repeats
    for x in rows:
        seen = readings_of(x, log)
        assert len(seen) == n, (x.seq, x.kind, len(seen))
        want = changer.white_deg if x.kind == "white" else changer.sample_deg
        assert all(abs(pos - want) <= 0.2 for pos, _ in seen), (x.seq, x.kind, seen)
        if x.kind != "dark":
            assert all(same_direction(config, x) for _, config in seen), (x.seq, x.kind, seen)

    # the run ends parked, the sample in the beam
    for name, axis in r.axes.items():
        assert abs(parked[name] - axis.park_deg) <= axis.tolerance_deg, (name, parked[name])
    assert abs(parked["sample_changer"] - changer.sample_deg) <= 0.2

    # the processed BRDF: the same readings, only the dark's time interpolation moves
    got, want = load_samples(folder), load_samples(ref_folder)
    for a in ("phi_i", "theta_i", "phi_o", "theta_o"):
        np.testing.assert_array_equal(getattr(got, a), getattr(want, a))
    assert np.all(got.brdf.valid) and np.array_equal(got.brdf.valid, want.brdf.valid)
    assert_within(got.brdf.f_r, want.brdf.f_r, f_r_bound(want, ref_folder, c), "f_r resumed vs uninterrupted")
    assert np.max(np.abs(got.brdf.f_r * np.pi / 0.3 - 1)) < 0.03
