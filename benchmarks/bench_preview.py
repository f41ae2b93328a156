"""Render times of the report's previews (processing/preview.py): a Cook–Torrance and a
ScatteredBRDF reconstructed from 5,000 random samples of it, point light and environment.

    .venv/bin/python benchmarks/bench_preview.py [--samples S] [--repeats K]

Each BRDF is rendered at the settings a preview figure gives it (preview_settings: smaller
and with fewer environment directions for a ScatteredBRDF) and, for comparison, both at the
default ones. Machines here are shared and noisy: each time is the best of K interleaved
repeats, and the ratio to the Cook–Torrance's in the same run is the portable figure.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import interleaved

from processing.geometry import spherical_to_vector
from processing.models import CookTorrance
from processing.preview import DEFAULT_DIRECTIONS, DEFAULT_SIZE, preview_settings, render_sphere
from processing.scattered import ScatteredBRDF

#: The demo's sample.
TRUTH = CookTorrance(0.25, 0.6, 0.25, 1.5)


def reconstruction(samples: int, seed: int = 1) -> ScatteredBRDF:
    """ScatteredBRDF of ``samples`` pairs uniform in solid angle, noise-free, fitted prior, k by LOO."""
    rng = np.random.default_rng(seed)
    theta = np.degrees(np.arccos(rng.uniform(0.0, 1.0, (2, samples))))
    phi = rng.uniform(0.0, 360.0, (2, samples))
    f = TRUTH.eval(spherical_to_vector(np.radians(theta[0]), np.radians(phi[0])),
                   spherical_to_vector(np.radians(theta[1]), np.radians(phi[1])))
    return ScatteredBRDF.from_samples(phi[0], theta[0], phi[1], theta[1], f, isotropic=True, reciprocal=True,
                                      prior="fit")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rec = reconstruction(args.samples)
    print(f"{rec!r}")
    cases = {}
    for name, brdf in (("CookTorrance", TRUTH), ("ScatteredBRDF", rec)):
        size, directions, _ = preview_settings([brdf])
        settings = {(size, directions)} | ({(DEFAULT_SIZE, DEFAULT_DIRECTIONS)} if name == "CookTorrance" else set())
        for s, k in sorted(settings):
            for light in ("point", "environment"):
                cases[f"{name:13s} {light:11s} {s:3d} px, K = {k:3d}"] = (
                    lambda b=brdf, s=s, k=k, light=light: render_sphere(b, size=s, light=light, directions=k))
    times = interleaved(cases, args.repeats)
    base = {light: times[f"{'CookTorrance':13s} {light:11s} {DEFAULT_SIZE:3d} px, K = {DEFAULT_DIRECTIONS:3d}"]
            for light in ("point", "environment")}
    for label, t in times.items():
        light = "environment" if "environment" in label else "point"
        print(f"{label}: {t:8.3f} s  ({t / base[light]:7.1f} x Cook–Torrance at the default settings)")


if __name__ == "__main__":
    main()
