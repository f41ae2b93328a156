"""acquisition.cli.demo: ``gonio demo`` runs the main job end to end and resumes, its check fails
the demo when a stated error is off; its help and the embedded bench and campaign it runs,
which must parse and plan as its description says (fast: no run)."""

from __future__ import annotations

import re
import tomllib

from acquisition.cli import main


def test_demo_runs_the_whole_job_and_resumes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for step in ("1. plan", "2. run", "3. process", "4. check", "Cook–Torrance fit"):
        assert step in text
    assert "nan" not in text.lower()
    for name in ("matrix.npz", "textures.exr", "brdf.binary", "brdf.bsdf", "fits.json", "report.md", "figures/preview.png"):
        assert (out / "products" / name).exists()
    # every product it writes is stated with its held-out error, beside the true one
    stated = dict(re.findall(r"^\s+(matrix\.npz|textures\.exr|fits\.json CookTorrance)\s+([0-9.]+)%", text, re.M))
    assert set(stated) == {"matrix.npz", "textures.exr", "fits.json CookTorrance"}, text
    assert "4. check: every stated error within a factor 1.5 of the true one: passed" in text
    assert main(["demo", "--out", str(out)]) == 0  # a second run resumes: nothing left to measure
    assert "(0 steps this time" in capsys.readouterr().out
    from acquisition.cli import demo

    monkeypatch.setattr(demo, "HONESTY_FACTOR", 1.0)  # a check that cannot pass makes the demo fail
    assert main(["demo", "--out", str(out)]) == 1
    assert "4. check: every stated error within a factor 1 of the true one: FAILED for" in capsys.readouterr().out


def test_the_help_is_the_description_as_written(capsys):
    from acquisition.cli import demo

    assert main(["demo", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--out DIR" in out and "default ./gonio-demo; an existing demo run is resumed" in " ".join(out.split())
    # the paragraphs as written (RawDescriptionHelpFormatter), without their reST markup
    first = demo.__doc__.strip().splitlines()[0].replace("``", "")
    assert first in out and "defaults/demo_rig.toml" in out and "``" not in out


def test_the_embedded_bench_and_campaign_are_what_the_demo_says():
    from acquisition.campaign import parse_campaign
    from acquisition.cli.demo import DEFAULTS
    from acquisition.designs import AdaptiveDesign
    from acquisition.planner import make_plan
    from drivers.rig import parse_rig
    from simulator.sample import sample_from_table

    rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "defaults/demo_rig.toml")
    text = (DEFAULTS / "demo_adaptive.toml").read_text()
    campaign = parse_campaign(tomllib.loads(text), "defaults/demo_adaptive.toml", text)
    assert isinstance(campaign.design, AdaptiveDesign) and campaign.design.budget_h == 0.25  # a quarter of an hour
    assert campaign.scan.mode == "stop-and-go" and rig.detector is not None and rig.light is not None
    assert all(bus.driver == "simulated" for bus in rig.buses.values())  # nothing of it is hardware
    truth = sample_from_table(rig.sample, rig.path).model
    assert type(truth).__name__ == "CookTorrance" and re.search(r"roughness=0\.25\b", repr(truth))
    plan = make_plan(campaign, rig)  # the pilot: the demo's first step
    assert 0 < len(plan) and 0 < plan.estimate["total_s"] < campaign.design.budget_h * 3600
