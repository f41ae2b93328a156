"""A scripted campaign: what a campaign file cannot express.

Runs on the simulated demo bench (no hardware needed):

    .venv/bin/python examples/scripted_campaign.py [OUT_DIR]

1. A loop over integration times: the same in-plane sweep measured three times, one
   campaign folder per setting (each resumable on its own).
2. A custom sequence of configurations (a retro-reflection sweep), planned for speed and
   run through the same journal and runner as any campaign.
"""

from __future__ import annotations

import sys
import tomllib
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np

from acquisition import Campaign, Grid, plan_configurations, run_campaign
from acquisition.reduction.reduce import load_samples
from drivers.rig import parse_rig


def demo_rig():
    text = (resources.files("acquisition") / "defaults" / "demo_rig.toml").read_text()
    return parse_rig(tomllib.loads(text), "demo_rig.toml")


def main(out: Path) -> None:
    rig = demo_rig()
    base = Campaign("sweep", sample="demo Cook–Torrance", seed=1,
                    grid=Grid(None, 90.0, theta_i_deg=(30.0,), phi_i_deg=(0.0,),
                              theta_o_deg=tuple(np.arange(5.0, 81.0, 5.0)), phi_o_deg=(180.0,)),
                    dark_every=20, white_every_s=300.0, white_config_deg=(0.0, 10.0, 180.0, 30.0))

    # 1. a loop over integration times
    for integration_s in (0.005, 0.02, 0.1):
        campaign = replace(base, name=f"sweep-{integration_s:g}s", exposures_s=(integration_s,), repeats=3)
        folder = out / campaign.name
        result = run_campaign(campaign, rig, folder, simulate=True)
        s = load_samples(folder)
        rel = np.nanmedian(s.brdf.sigma / s.brdf.f_r)
        print(f"{campaign.name}: {result.samples_done} samples, median relative uncertainty {rel:.2e}")

    # 2. a custom sequence: retro-reflection (ωo next to ωi, beyond the occlusion angle)
    theta = np.arange(10.0, 71.0, 10.0)
    campaign = replace(base, name="retro", exposures_s=(0.02,))
    plan = plan_configurations(campaign, rig, 0.0, theta, 0.0, theta + rig.geometry.min_separation_deg + 1.0)
    result = run_campaign(campaign, rig, out / "retro", simulate=True, plan=plan)
    s = load_samples(out / "retro")
    for t, f in zip(s.theta_i, s.brdf.f_r):
        print(f"  retro theta_i {t:4.0f} deg: f_r = {f:.4f} 1/sr")
    print(f"results in {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("gonio-example"))
