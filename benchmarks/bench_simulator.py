"""Simulated sensor throughput against the cost of the bare model on the same directions.

    .venv/bin/python benchmarks/bench_simulator.py [--configs N] [--repeats K]

Photocell: readings per second for an N-configuration campaign on the vectorized path
(aperture quadrature + keyed noise + meter ranging), against one bare ``model.eval`` per
configuration, and against ``model.eval`` on every aperture node (what the quadrature must
cost at least). Camera: frames per second at 1024×768 against ``model.eval`` on the same
per-pixel directions. Ratios are the result; absolute rates drift on shared machines.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import best_of

from drivers.kinematics import Geometry, directions
from processing.models import CookTorrance
from simulator.photocell import PhotocellModel, noisy_reading_a, photocurrent_a


def bench_photocell(n: int, repeats: int) -> None:
    rng = np.random.default_rng(0)
    phi_i, phi_o = rng.uniform(-180, 180, n), rng.uniform(-180, 180, n)
    theta_i, theta_o = rng.uniform(0, 80, n), rng.uniform(0, 80, n)
    model = CookTorrance(0.3, 0.6, 0.1, 1.5, geometry="smith")
    geo, cell = Geometry(), PhotocellModel()
    wi, wo = directions(phi_i, theta_i), directions(phi_o, theta_o)
    nodes = cell.aperture_nodes[0] * cell.aperture_nodes[1]
    wi_nodes = np.repeat(wi, nodes, axis=0)
    wo_nodes = np.repeat(wo, nodes, axis=0)

    def readings():
        mean = photocurrent_a(model, geo, cell, phi_i, theta_i, phi_o, theta_o, 4.0)
        noisy_reading_a(mean, cell, 1, phi_i, theta_i, phi_o, theta_o)

    t_read = best_of(readings, repeats)[0]
    t_eval = best_of(lambda: model.eval(wi, wo), repeats)[0]
    t_nodes = best_of(lambda: model.eval(wi_nodes, wo_nodes), max(1, repeats // 2))[0]
    print(f"photocell, {n:,} configurations, {nodes} aperture nodes each, best of {repeats}")
    print(f"  readings/s                                  {n / t_read:>14,.0f}")
    print(f"  time vs one bare model.eval per config      {t_read / t_eval:>14.1f}x")
    print(f"  time vs model.eval on every aperture node   {t_read / t_nodes:>14.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-camera", action="store_true", help="skip the camera part")
    args = ap.parse_args()
    bench_photocell(args.configs, args.repeats)
    if not args.no_camera:  # camera frames/s at 1024x768 against the bare model (bench_camera_render.py)
        import runpy
        import sys
        from pathlib import Path

        print()
        sys.argv = [sys.argv[0], "--repeats", str(args.repeats)]
        runpy.run_path(str(Path(__file__).with_name("bench_camera_render.py")), run_name="__main__")


if __name__ == "__main__":
    main()
