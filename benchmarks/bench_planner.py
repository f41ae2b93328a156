"""Planner throughput and plan quality.

    .venv/bin/python benchmarks/bench_planner.py

Configurations planned per second for ~10^4, 10^5 and 10^6 configurations (full
anisotropic grids, R = 10, 18, 32: R^4 configurations), and, for the default campaign and
for a full anisotropic grid, the planned duration against the naive lexicographic order
and against the lower bound — all with the rig's motion model, measured in the same run.
"""

from __future__ import annotations

import time
import tomllib
from dataclasses import replace
from importlib import resources

from acquisition.campaign import Grid, parse_campaign
from acquisition.planner import make_plan
from drivers.rig import parse_rig


def main() -> None:
    d = resources.files("acquisition") / "defaults"
    rig = parse_rig(tomllib.loads((d / "demo_rig.toml").read_text()), "demo_rig.toml")
    text = (d / "demo_campaign.toml").read_text()
    default = parse_campaign(tomllib.loads(text), "demo_campaign.toml", text)
    print("planner throughput (full anisotropic grids on the demo rig)")
    print(f"{'R':>4}{'configurations':>16}{'seconds':>10}{'configs/s':>14}")
    for R in (10, 18, 32):
        c = replace(default, grid=Grid(R, 80.0), isotropic=False, reciprocal=False)
        t0 = time.perf_counter()
        plan = make_plan(c, rig)
        dt = time.perf_counter() - t0
        print(f"{R:>4}{plan.full_grid:>16,}{dt:>10.2f}{plan.full_grid / dt:>14,.0f}")
    print("\nplan quality (hardware time, same motion model)")
    print(f"{'campaign':<34}{'to measure':>11}{'planned h':>11}{'naive/plan':>12}{'plan/bound':>12}")
    for label, c in (("default (R=8, isotropic+reciprocal)", default),
                     ("full anisotropic R=16",
                      replace(default, grid=Grid(16, 80.0), isotropic=False, reciprocal=False))):
        plan = make_plan(c, rig)
        e = plan.estimate
        print(f"{label:<34}{len(plan):>11,}{e['total_s'] / 3600:>11.2f}{e['naive_order_total_s'] / e['total_s']:>12.3f}"
              f"{e['total_s'] / e['lower_bound_total_s']:>12.3f}")


if __name__ == "__main__":
    main()
