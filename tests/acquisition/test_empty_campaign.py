"""A campaign that leaves no configuration to measure is refused — by ``gonio plan`` and by
``gonio run``, in one line naming the campaign file and its keys, exit 2, nothing written —
instead of "succeeding" with 0 of 0 samples."""

import pytest

from acquisition.cli import main

from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG

EMPTY = {
    # one cell: ωi and ωo in the same one, closer than the arms can come
    "resolution = 1": ('[grid] resolution = 1, max_zenith_deg = 80', CAMPAIGN.replace("resolution = 4", "resolution = 1")),
    # every direction within 1.4° of the normal: the two arms cannot both be there
    "max_zenith_deg = 1.4": ('[grid] resolution = 4, max_zenith_deg = 1.4',
                             CAMPAIGN.replace("max_zenith_deg = 80.0", "max_zenith_deg = 1.4")),
    "a fly scan": ('[grid] resolution = 1, max_zenith_deg = 80',
                   CAMPAIGN.replace("resolution = 4", "resolution = 1") + '\n[scan]\nmode = "fly"\n'),
}


@pytest.mark.parametrize("case", sorted(EMPTY))
@pytest.mark.parametrize("command", ["plan", "run"])
def test_an_empty_campaign_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys, case, command):
    keys, text = EMPTY[case]
    campaign = tmp_path / "empty.toml"
    campaign.write_text(text)
    out = tmp_path / ("out" if command == "run" else "plan.json")
    args = [command, str(campaign), "--rig", str(SIM_RIG), "--out", str(out)] + (["--simulate"] if command == "run" else [])
    assert main(args) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{campaign}: {keys} leaves no configuration to measure" in err
    assert "left out (" in err and "samples in" not in captured.out
    assert not out.exists()  # no folder (so no journal), no plan file


def test_a_campaign_with_configurations_still_plans_and_runs(tmp_path):
    campaign = tmp_path / "c.toml"
    campaign.write_text(CAMPAIGN)
    assert main(["plan", str(campaign), "--rig", str(SIM_RIG)]) == 0
    assert main(["run", str(campaign), "--rig", str(SIM_RIG), "--out", str(tmp_path / "out"), "--simulate"]) == 0
