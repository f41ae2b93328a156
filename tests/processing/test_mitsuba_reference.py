"""Cross-check against values computed with Mitsuba 3 (tests/data/mitsuba_reference_values.json)."""

import json
from pathlib import Path

import numpy as np
import pytest

from processing.geometry import spherical_to_vector
from processing.microfacet import smith_g1_from
from processing.models import CookTorrance, Lambert, beckmann, fresnel_conductor, fresnel_dielectric

REF = json.loads((Path(__file__).parent.parent / "data" / "mitsuba_reference_values.json").read_text())
# Mitsuba computes in float32: agreement to 1e-5 relative is what float32 allows at these values.
RTOL = 1e-5


def walter_g1(theta, alpha):
    """Mitsuba's G1: Walter et al. 2007's rational approximation of the Beckmann Smith term."""
    a = 1.0 / (alpha * np.tan(theta)) if theta > 0 else np.inf
    return 1.0 if a >= 1.6 else (3.535 * a + 2.181 * a * a) / (1 + 2.276 * a + 2.577 * a * a)


def exact_g1(theta, alpha):
    return float(smith_g1_from(np.cos(theta), np.sin(theta), alpha))


def test_provenance_is_kept():
    assert REF["generator"].startswith("mitsuba 3")


@pytest.mark.parametrize("row", REF["beckmann_D"], ids=lambda r: f"a{r['alpha']}-t{r['theta_h_deg']}")
def test_beckmann_D(row):
    d = beckmann(np.cos(np.radians(row["theta_h_deg"])), row["alpha"])
    # float32 flushes values below ~1e-38 to 0; compare those to an absolute bound
    assert d == pytest.approx(row["D"], rel=RTOL, abs=1e-37)


@pytest.mark.parametrize("row", REF["smith_G1"], ids=lambda r: f"a{r['alpha']}-t{r['theta_v_deg']}")
def test_smith_g1_exact_erf_form(row):
    theta = np.radians(row["theta_v_deg"])
    g1 = exact_g1(theta, row["alpha"])
    assert g1 == pytest.approx(row["G1"], abs=3e-3)  # the approximation's own error
    assert walter_g1(theta, row["alpha"]) == pytest.approx(row["G1"], rel=RTOL)  # we read their convention right


@pytest.mark.parametrize("row", REF["fresnel_dielectric"], ids=lambda r: f"n{r['eta']}-c{r['cos_i']}")
def test_fresnel_dielectric(row):
    assert fresnel_dielectric(row["cos_i"], row["eta"]) == pytest.approx(row["F"], rel=RTOL)


@pytest.mark.parametrize("row", REF["fresnel_conductor"], ids=lambda r: f"n{r['n']}-k{r['k']}-c{r['cos_i']}")
def test_fresnel_conductor(row):
    assert fresnel_conductor(row["cos_i"], row["n"], row["k"]) == pytest.approx(row["F"], rel=RTOL)


def _directions(row):
    wi = spherical_to_vector(np.radians(row["theta_i"]), np.radians(row.get("phi_i", 0.0)))
    wo = spherical_to_vector(np.radians(row["theta_o"]), np.radians(row["phi_o"]))
    return wi, wo


def _walter_over_exact(row):
    """Factor that turns our exact-Smith value into Mitsuba's Walter-Smith value."""
    a, ti, to = row["alpha"], np.radians(row["theta_i"]), np.radians(row["theta_o"])
    return walter_g1(ti, a) * walter_g1(to, a) / (exact_g1(ti, a) * exact_g1(to, a))


@pytest.mark.parametrize("row", REF["roughconductor"], ids=lambda r: f"a{r['alpha']}-{r['theta_i']}-{r['theta_o']}-{r['phi_o']}")
def test_rough_conductor(row):
    model = CookTorrance(0.0, 1.0, row["alpha"], complex(row["eta"], row["k"]), fresnel="conductor", geometry="smith")
    wi, wo = _directions(row)
    f = float(model.eval(wi, wo))
    assert f * _walter_over_exact(row) == pytest.approx(row["f_r"], rel=RTOL)
    assert f == pytest.approx(row["f_r"], rel=6e-3)  # two G1 factors, 3e-3 each
    # Mitsuba's eval includes the foreshortening cos θo
    assert f * np.cos(np.radians(row["theta_o"])) * _walter_over_exact(row) == pytest.approx(row["eval_f_cos"], rel=RTOL)


@pytest.mark.parametrize("row", REF["roughplastic_black_diffuse"],
                         ids=lambda r: f"a{r['alpha']}-{r['theta_i']}-{r['theta_o']}-{r['phi_o']}")
def test_rough_plastic_specular_lobe(row):
    model = CookTorrance(0.0, 1.0, row["alpha"], row["int_ior"], fresnel="exact", geometry="smith")
    wi, wo = _directions(row)
    assert float(model.eval(wi, wo)) * _walter_over_exact(row) == pytest.approx(row["f_r"], rel=RTOL)


@pytest.mark.parametrize("row", REF["diffuse"], ids=lambda r: f"{r['theta_i']}-{r['theta_o']}")
def test_diffuse(row):
    wi = spherical_to_vector(np.radians(row["theta_i"]), 0.0)
    wo = spherical_to_vector(np.radians(row["theta_o"]), np.radians(row["phi_o"]))
    assert float(Lambert(row["rho"]).eval(wi, wo)) == pytest.approx(row["f_r"], rel=RTOL)
