"""The monitor page counts a fly scan's progress in configurations: a segment row covers
every configuration its path passes through."""

import json
import tomllib
from pathlib import Path

from acquisition.campaign import parse_campaign
from acquisition.monitor.state import Monitor
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

DEFAULTS = Path(__file__).resolve().parents[2] / "acquisition" / "defaults"


def test_a_finished_fly_run_shows_every_configuration_done(tmp_path):
    text = (DEFAULTS / "demo_campaign.toml").read_text().replace("resolution = 8", "resolution = 4") \
        + '\n[scan]\nmode = "fly"\n'
    result = run_campaign(parse_campaign(tomllib.loads(text), "fly.toml", text), load_rig(DEFAULTS / "demo_rig.toml"),
                          tmp_path / "fly", simulate=True)
    state = json.loads(Monitor(tmp_path / "fly").state_json())
    progress = state.get("progress", state)
    assert progress["planned"] == result.samples_planned > 0
    assert progress["done"] == progress["planned"] and progress["finished"]
