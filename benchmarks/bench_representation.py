"""Specular-aware representation: relative error against J in every parametrization.

    .venv/bin/python benchmarks/bench_representation.py [--resolution 16] [--no-merl]

Two materials, both measured in the same run:

- the demo's (Cook–Torrance kd 0.25, ks 0.6, m 0.25, n 1.5, Smith; ``gonio demo``);
- one outside every model family: a MERL table tabulated from two Cook–Torrance lobes of
  different roughness (m 0.08 and 0.4) plus a retro-reflective term (a narrow lobe around
  ωo = ωi), evaluated by the table's own nearest-bin lookup, as a measured MERL file is.

For each, the relative Frobenius error ‖M − M̂‖/‖M‖ over the valid cells at J = 1, 2, 4, 8:

- ``standard`` — the slides' (ωi, ωo) matrix up to the demo's 80°, plain SVD (and up to 90°);
- ``half-diff`` — (ωh in √θh cells, ωd) over the whole hemisphere, its structurally empty
  cells as the BRDF's zeros, plain SVD (the bars: J = 4 <= 4 %, J = 8 <= 0.5 % on the demo);
- ``half-diff 80°`` — the same cells limited to θi, θo <= 80°, plain SVD and the completion
  (empty cells left out of the fit, ALS);
- the homomorphic factorization p(ωi)·q(ωh)·p(ωo) (one "term"; positive factors) when
  :mod:`processing.homomorphic` is there.

Then the ratio standard / half-diff of the errors per J, and each factorization's wall time
over the standard plain SVD's at the same J (the baseline, in the same run: machines here
are shared and noisy, so only ratios are results).
"""

from __future__ import annotations

import argparse
import importlib.util
import time

import numpy as np
from materials import TwoLobesAndRetro

from processing.factorize import factorize
from processing.matrix import brdf_matrix
from processing.models import CookTorrance
from processing.parametrization import get_parametrization

TERMS = (1, 2, 4, 8)
MAX_ZENITH_DEG = 80.0
BARS = {4: 0.04, 8: 0.005}


def _errors(model, R: int) -> dict[str, dict[int, tuple[float, float]]]:
    """label -> J -> (relative error, seconds)."""
    hd = get_parametrization("half-diff")
    cases = {
        "standard": (brdf_matrix(model, R, max_zenith_deg=MAX_ZENITH_DEG), None, "zeros"),
        "standard 90°": (brdf_matrix(model, R), None, "zeros"),
        "half-diff": (brdf_matrix(model, R, parametrization="half-diff"), ~hd.valid(R), "zeros"),
    }
    m80 = brdf_matrix(model, R, parametrization="half-diff", max_zenith_deg=MAX_ZENITH_DEG)
    cases["half-diff 80°"] = (m80, ~hd.valid(R, MAX_ZENITH_DEG), "zeros")
    cases["half-diff 80° completion"] = (m80, ~hd.valid(R, MAX_ZENITH_DEG), "unknown")
    out = {}
    for label, (m, empty, how) in cases.items():
        out[label] = {}
        for j in TERMS:
            t0 = time.perf_counter()
            fac = factorize(m, j, empty=empty, empty_as=how, tol=1e-6)
            out[label][j] = (fac.relative_error, time.perf_counter() - t0)
    return out


def _homomorphic(model, R: int):
    if importlib.util.find_spec("processing.homomorphic") is None:
        return None
    from processing import homomorphic

    fn = getattr(homomorphic, "homomorphic_factorize", None)
    if fn is None:
        return None
    m = brdf_matrix(model, R, max_zenith_deg=MAX_ZENITH_DEG)
    from processing.matrix import BRDFMatrix, CellState

    bm = BRDFMatrix(R, MAX_ZENITH_DEG, m, np.ones(m.shape, np.int64), np.zeros(m.shape),
                    np.full(m.shape, CellState.MEASURED, np.uint8))
    t0 = time.perf_counter()
    fac = fn(bm)
    return fac.relative_error, time.perf_counter() - t0


def report(name: str, model, R: int) -> None:
    errors = _errors(model, R)
    print(f"\n{name} at R = {R} (N = {R * R}): relative error [%] at J = {', '.join(map(str, TERMS))}")
    width = max(map(len, errors)) + 2
    for label, by_j in errors.items():
        print(f"  {label:<{width}}" + "".join(f"{100 * by_j[j][0]:>9.3f}" for j in TERMS))
    homo = _homomorphic(model, R)
    if homo is not None:
        print(f"  {'homomorphic p·q·p':<{width}}{100 * homo[0]:>9.3f}   (one product of positive factors)")
    ratio = [errors["standard"][j][0] / max(errors["half-diff"][j][0], 1e-300) for j in TERMS]
    print(f"  {'standard / half-diff':<{width}}" + "".join(f"{r:>9.1f}" for r in ratio))
    print("  wall time / standard plain SVD at the same J (baseline, this run):")
    for label, by_j in errors.items():
        if label.startswith("standard"):
            continue
        print(f"    {label:<{width}}" + "".join(f"{by_j[j][1] / errors['standard'][j][1]:>9.2f}" for j in TERMS))
    if homo is not None:
        print(f"    {'homomorphic':<{width}}{homo[1] / errors['standard'][1][1]:>9.2f}   (against J = 1)")
    if name.startswith("demo"):
        met = {j: errors["half-diff"][j][0] <= bar for j, bar in BARS.items()}
        print("  bars (half-diff, plain SVD): " + ", ".join(
            f"J = {j} <= {100 * BARS[j]:g} %: {'met' if ok else 'NOT met'} ({100 * errors['half-diff'][j][0]:.3f} %)"
            for j, ok in met.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--resolution", type=int, default=16)
    ap.add_argument("--no-merl", action="store_true",
                    help="skip the out-of-family MERL material (its table takes ~10 s)")
    args = ap.parse_args()
    report("demo material (Cook–Torrance kd 0.25, ks 0.6, m 0.25, n 1.5, Smith)",
           CookTorrance(0.25, 0.6, 0.25, 1.5, geometry="smith"), args.resolution)
    if not args.no_merl:
        from processing.merl import MERLBRDF, tabulate

        t0 = time.perf_counter()
        table = MERLBRDF(tabulate(TwoLobesAndRetro()), invalid="zero", name="two lobes + retro")
        print(f"\n(MERL table of two lobes + retro-reflection tabulated in {time.perf_counter() - t0:.1f} s)")

        class Grey:  # the table's green channel: one BRDF, as the demo's
            channels = None

            def eval(self, wi, wo):
                return table.eval(wi, wo)[..., 1]

            def __repr__(self):
                return "MERL(two lobes + retro), G"

        report("MERL table outside the model family (two lobes + retro-reflection)", Grey(), args.resolution)


if __name__ == "__main__":
    main()
