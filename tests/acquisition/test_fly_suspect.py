"""Readings a meter flags (the Newport's busy bit while auto-ranging) are journalled with
their segment and left out by the reduction — as samples and as neighbours of the smear model."""

import json
import sqlite3
import tomllib
from pathlib import Path

import numpy as np

from acquisition.campaign import parse_campaign
from acquisition.reduction.reduce import load_samples
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig
from drivers.roles import BufferedReadings

DEFAULTS = Path(__file__).resolve().parents[2] / "acquisition" / "defaults"


def test_flagged_readings_are_left_out_of_the_samples(tmp_path, caplog):
    text = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", "resolution = 4") \
        + '\n[scan]\nmode = "fly"\n'
    folder = tmp_path / "fly"
    run_campaign(parse_campaign(tomllib.loads(text), "fly.toml", text), load_rig(DEFAULTS / "demo_rig.toml"), folder,
                 simulate=True)
    before = load_samples(folder)
    with Journal.open(folder) as j:
        row, rec = next(iter(j.segments()))
    n = len(row.readings[0])
    state = dict(row.device_state)
    state["fly"] = {**rec, "suspect": [0, n // 2, n - 1]}
    con = sqlite3.connect(folder / "journal.sqlite")
    with con:
        con.execute("UPDATE samples SET device_state = ? WHERE seq = ?", (json.dumps(state), row.seq))
    con.close()
    caplog.set_level("WARNING")
    after = load_samples(folder)
    assert len(after.phi_i) == len(before.phi_i) - 3
    assert "flagged by the meter 3" in caplog.text
    assert np.all(np.isfinite(after.brdf.f_r[after.brdf.valid]))


def test_buffered_readings_carry_no_flags_by_default():
    b = BufferedReadings(values=np.zeros(3), t_s=np.arange(3.0))
    assert b.suspect is None


def test_a_keithleys_buffer_read_back_is_in_the_fly_estimate():
    """TRAC:DATA? sends ~43 bytes a reading after each segment: at 9600 baud 45 ms, more than a
    reading's interval — the plan counts it, and a faster line makes it cheaper."""
    import dataclasses

    from drivers.detector_timing import detector_timing

    def transfer_s_per_reading(rig):
        return detector_timing(rig.detector).readback_s_per_reading

    rig = load_rig(DEFAULTS / "demo_rig.toml")
    assert transfer_s_per_reading(rig) == 0.0  # the simulated photocell
    k = dataclasses.replace(rig, detector=dataclasses.replace(rig.detector, driver="keithley6485", options={}))
    fast = dataclasses.replace(k, detector=dataclasses.replace(k.detector, options={"baudrate": 57600}))
    assert transfer_s_per_reading(k) == 43 * 10 / 9600
    assert transfer_s_per_reading(fast) == 43 * 10 / 57600
