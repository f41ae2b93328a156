"""One runner per campaign folder (acquisition.run.folder_lock), every run kind, against a real
process that holds the folder."""

import tomllib

import pytest

from acquisition.campaign import parse_campaign
from acquisition.run.folder_lock import LOCK_NAME, hold_folder, interrupted_by, running
from acquisition.run.staged import run_campaign
from drivers.ownership import Busy
from drivers.rig import load_rig

from ..holders import holding
from . import test_adaptive_fly, test_adaptive_stages
from .test_fly import DEMO_RIG, FLY

CAMPAIGNS = {
    "stop-and-go": (run_campaign, (DEMO_RIG.parent / "demo_campaign.toml").read_text()),
    "fly": (run_campaign, FLY),
    "adaptive": (run_campaign, test_adaptive_stages.CAMPAIGN.format(budget=0.1, extra="")),
    "adaptive fly": (run_campaign, test_adaptive_fly.CAMPAIGN.format(budget=0.04, extra="")),
}


@pytest.mark.parametrize("kind", list(CAMPAIGNS))
def test_every_run_kind_refuses_a_folder_another_process_runs_into(kind, tmp_path):
    run, text = CAMPAIGNS[kind]
    campaign = parse_campaign(tomllib.loads(text), "c.toml", text)
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "notes.txt").write_text("the operator's")
    code = f"from acquisition.run.folder_lock import hold_folder\nheld = hold_folder({str(folder)!r})\nheld.__enter__()"
    with holding(code) as proc:
        assert running(folder).pid == proc.pid
        with pytest.raises(Busy, match=f"campaign folder {folder}: in use by PID {proc.pid} .*nothing was written"):
            run(campaign, load_rig(DEMO_RIG), folder, simulate=True)  # simulated: no port, the folder still
        assert sorted(p.name for p in folder.iterdir()) == sorted([LOCK_NAME, "notes.txt"])
        assert (folder / "notes.txt").read_text() == "the operator's"


def test_the_folder_lock_is_free_again_after_the_run_and_leaves_nothing(tmp_path):
    text = test_adaptive_stages.CAMPAIGN.format(budget=0.001, extra="")
    campaign = parse_campaign(tomllib.loads(text), "c.toml", text)
    with pytest.raises(ValueError, match="design.budget_h"):  # refused before anything is written: no folder made
        run_campaign(campaign, load_rig(DEMO_RIG), tmp_path / "runs" / "new", simulate=True)
    assert not (tmp_path / "runs").exists()
    folder = tmp_path / "held"
    with hold_folder(folder):
        assert running(folder) is not None and (folder / LOCK_NAME).exists()
    assert not folder.exists()  # made for a run that wrote nothing: removed again
    folder.mkdir()
    with hold_folder(folder), hold_folder(folder):  # re-entrant within a process
        pass
    assert running(folder) is None and interrupted_by(folder) is None and list(folder.iterdir()) == []
