"""acquisition.run.staged, the one run loop: a design without stages is one stage, resumed in the
journal's order; a staged design's records — each stage, the plan's order and summary — are in
the journal before the stage's first row, and the last one's assessment after it; the records
are read back in order or refused as corrupt; a campaign that cannot run is refused before
anything is written. (Resume after kills: test_adaptive_stages.py, test_adaptive_fly.py.)"""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace

import pytest

from acquisition.campaign import Scan, load_campaign
from acquisition.designs import adaptive_stages
from acquisition.designs.adaptive_stages import ADAPTIVE_STAGES, pilot_stage
from acquisition.planner import make_plan
from acquisition.run.journal import Journal
from acquisition.run.staged import read_stages, run_campaign
from drivers.rig import load_rig, parse_rig

from .campaign_examples import CAMPAIGN
from .test_adaptive_stages import DEMO_RIG, campaign
from .test_camera_campaign import camera_rig_text
from .test_manual import SIM_RIG

STAGE_KEY, FINAL_KEY = ADAPTIVE_STAGES.stage_key, ADAPTIVE_STAGES.final_key


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


def meta_of(folder):
    with Journal.open(folder, read_only=True) as j:
        return j.meta(), list(j.rows("sample"))


def test_a_design_without_stages_is_one_stage_resumed_in_its_order(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    c, rig = load_campaign(path), load_rig(SIM_RIG)
    result = run_campaign(c, rig, tmp_path / "run", simulate=True)
    meta, rows = meta_of(tmp_path / "run")
    assert result.samples_done == result.samples_planned == len(make_plan(c, rig)) == len(rows)
    assert not any(k.startswith("adaptive") for k in meta)  # no stage records
    assert [r.config_index for r in rows] == json.loads(meta["plan_order"])  # run in the recorded order
    again = run_campaign(c, rig, tmp_path / "run", simulate=True)
    assert again.steps_taken == 0 and again.samples_done == result.samples_done


class Stop(Exception):
    """The process dying between two stages."""


def stopped_at(monkeypatch, call: int):
    real, calls = adaptive_stages.next_stage, []

    def next_stage(*args):
        calls.append(1)
        if len(calls) == call:
            raise Stop
        return real(*args)

    monkeypatch.setattr(adaptive_stages, "next_stage", next_stage)


@pytest.mark.parametrize("measured", [1, 2])
def test_a_stages_records_are_in_the_journal_before_its_rows(rig, tmp_path, monkeypatch, measured):
    c = campaign(budget=0.04)
    stopped_at(monkeypatch, measured)  # stages 0 .. measured-1 measured, the next not yet decided
    with pytest.raises(Stop):
        run_campaign(c, rig, tmp_path / "run", simulate=True)
    meta, rows = meta_of(tmp_path / "run")
    stages = read_stages(meta, ADAPTIVE_STAGES)
    assert len(stages) == measured and FINAL_KEY not in meta
    assert stages[0] == pilot_stage(c, rig)  # the pilot as its record reads back
    order = [g for s in stages for g in s.grid_index]
    assert json.loads(meta["plan_order"]) == order == [r.config_index for r in rows]  # every row of a recorded stage
    summary = json.loads(meta["plan_summary"])["adaptive"]
    assert summary["stages"] == measured and summary["kinds"] == [s.kind for s in stages]
    assert summary["planned_h"] == pytest.approx(sum(s.planned_s for s in stages) / 3600.0, rel=1e-12)


def test_the_last_stage_is_followed_by_the_assessment_of_all_samples(rig, tmp_path):
    c = campaign(budget=0.04)
    result = run_campaign(c, rig, tmp_path / "run", simulate=True)
    meta, rows = meta_of(tmp_path / "run")
    stages = read_stages(meta, ADAPTIVE_STAGES)
    final = json.loads(meta[FINAL_KEY])
    assert set(final) == {"samples", "fit", "error_estimate", "stages"} and final["stages"] == len(stages) >= 2
    assert final["samples"] == len(rows) == result.samples_done == result.samples_planned == sum(len(s) for s in stages)


def test_stage_records_read_back_in_order_or_the_journal_is_corrupt(rig):
    c = campaign(budget=0.04)
    record = json.dumps(pilot_stage(c, rig).to_record())
    meta = {STAGE_KEY.format(0): record, STAGE_KEY.format(1): record, FINAL_KEY: "{}", "plan_order": "[]"}
    assert read_stages(meta, ADAPTIVE_STAGES) == [pilot_stage(c, rig)] * 2
    assert read_stages({"plan_order": "[]"}, ADAPTIVE_STAGES) == []
    gap = {STAGE_KEY.format(0): record, STAGE_KEY.format(2): record}
    with pytest.raises(ValueError) as e:
        read_stages(gap, ADAPTIVE_STAGES)
    assert str(e.value) == (f"journal: adaptive stage records out of sequence ({STAGE_KEY.format(2)} after 1 stages); "
                            "the journal is corrupt")


def test_a_campaign_that_cannot_run_is_refused_before_anything_is_written(rig, tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text(CAMPAIGN.replace("max_zenith_deg = 80.0", "max_zenith_deg = 1.0"))  # nothing reachable
    with pytest.raises(ValueError, match="leaves no configuration to measure"):
        run_campaign(load_campaign(path), load_rig(SIM_RIG), tmp_path / "empty", simulate=True)
    camera = parse_rig(tomllib.loads(camera_rig_text()), "camera.toml")
    flown = replace(campaign(budget=0.04), scan=Scan("fly"))  # a staged design flown: the scan's check first
    with pytest.raises(ValueError, match=r'scan\.mode: "fly" .* is a camera'):
        run_campaign(flown, camera, tmp_path / "flown", simulate=True)
    with pytest.raises(ValueError, match="less than the pilot"):
        run_campaign(campaign(budget=0.001), rig, tmp_path / "small", simulate=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.toml"]
