"""Model evaluations per second on 10^6 random direction pairs, with the ratio to Lambert's.

    .venv/bin/python benchmarks/bench_models.py [--pairs N] [--repeats K]

Machines here are shared and noisy: the absolute rates move from run to run, the ratios to
Lambert (measured in the same run, interleaved) are the result. Each figure is the best of
K repeats.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import interleaved

from processing.models import CookTorrance, Lambert, ModifiedPhong, Phong

MODELS = {
    "Lambert": Lambert(0.5),
    "Phong": Phong(0.2, 0.5, 50.0),
    "ModifiedPhong": ModifiedPhong(0.2, 0.5, 50.0),
    "CookTorrance beckmann/exact/v-cavity": CookTorrance(0.2, 0.5, 0.2, 1.5),
    "CookTorrance beckmann/schlick/smith": CookTorrance(0.2, 0.5, 0.2, 1.5, fresnel="schlick", geometry="smith"),
    "CookTorrance gaussian/exact/v-cavity": CookTorrance(0.2, 0.5, 0.2, 1.5, distribution="gaussian"),
    "CookTorrance conductor/smith": CookTorrance(0.0, 1.0, 0.2, 0.2 + 3.0j, fresnel="conductor", geometry="smith"),
    "ModifiedPhong RGB": ModifiedPhong([0.1, 0.2, 0.3], [0.5, 0.4, 0.3], 50.0),
    "CookTorrance conductor RGB": CookTorrance(0.0, 1.0, 0.2, [0.27 + 3.6j, 0.68 + 2.6j, 1.2 + 2.3j],
                                               fresnel="conductor"),
}


def hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    wi, wo = hemisphere(rng, args.pairs), hemisphere(rng, args.pairs)
    best = interleaved({name: (lambda m=model: m.eval(wi, wo)) for name, model in MODELS.items()}, args.repeats)
    base = best["Lambert"]
    print(f"{args.pairs:,} random direction pairs, best of {args.repeats}")
    print(f"{'model':<40}{'evals/s':>14}{'rate / Lambert':>16}")
    for name, t in best.items():
        print(f"{name:<40}{args.pairs / t:>14,.0f}{base / t:>16.2f}")


if __name__ == "__main__":
    main()
