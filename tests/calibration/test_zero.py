"""The zero-offset model (calibration.zero): the fit inverts the model exactly, the stations keep
to the limits and collision rules. The scans on a bench: test_zero_scan.py."""

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from calibration.zero import STEP_TOLERANCE_RAD, PeakMeasurement, ZeroSettings, fit_offsets, plan_stations, predict_peaks_deg
from drivers.rig import load_rig, parse_rig

from .zero_rigs import DEMO_RIG, ROTATING


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEMO_RIG)


def synthetic(rig, offsets, tilt, settings=ZeroSettings()):
    """Peaks exactly where the model puts them (no simulator): what fit_offsets must invert."""
    stations = plan_stations(rig, settings)
    nominal = [PeakMeasurement(st, scan, st.detector_azimuth_deg if scan == "detector_zenith" else st.detector_zenith_deg,
                               st.detector_zenith_deg if scan == "detector_zenith" else st.detector_azimuth_deg, 0.0)
               for st in stations for scan in st.scans]
    peaks = predict_peaks_deg(rig.kinematics, nominal, offsets, tilt)
    return [replace(m, peak_deg=float(p)) for m, p in zip(nominal, peaks)]


@pytest.mark.parametrize("kinematics_rig", ["demo", "rotating"])
def test_the_fit_inverts_the_model_exactly(rig, kinematics_rig):
    r = rig if kinematics_rig == "demo" else parse_rig(tomllib.loads(ROTATING), "turntable.toml")
    offsets = {"light_zenith": 1.3, "detector_azimuth": -2.1, "detector_zenith": 0.8}
    fit = fit_offsets(r.kinematics, synthetic(r, offsets, (0.6, -0.4)))
    # Derived from the stopping rule: Gauss–Newton on exact (zero-residual) data converges
    # quadratically, so once a step moves no parameter by more than STEP_TOLERANCE_RAD the
    # error left is far below that; what remains is rounding (measured <= 8e-15 deg on every
    # CPU configuration, issue 20). The peaks' residuals are J·error with |J| <= 2 per
    # parameter (a tilt moves the reflection twice), five parameters: <= 10 × the step.
    tol = float(np.degrees(STEP_TOLERANCE_RAD))
    for joint, value in offsets.items():
        assert fit.offsets_deg[joint] == pytest.approx(value, abs=tol)
    np.testing.assert_allclose(fit.mirror_tilt_deg, (0.6, -0.4), rtol=0, atol=tol)
    assert fit.residual_rms_deg < 10 * tol


def test_stations_respect_limits_and_collision_rules(rig):
    from drivers.kinematics import CollisionRule

    rules = (CollisionRule("detector below the light", {"detector_zenith": [-90.0, -1.0], "light_zenith": [15.0, 25.0]}),)
    guarded = replace(rig, geometry=replace(rig.geometry, collisions=rules))
    stations = plan_stations(guarded)
    assert stations and not any(st.held["light_zenith"] == 20.0 and st.detector_zenith_deg < 0 for st in stations)
    for st in stations:
        for joint, value in {**st.held, "detector_azimuth": st.detector_azimuth_deg, "detector_zenith": st.detector_zenith_deg}.items():
            assert rig.axes[joint].min_deg <= value <= rig.axes[joint].max_deg
