import numpy as np
import pytest

from drivers.errors import DeviceTimeoutError, OverRangeError
from drivers.kinematics import Geometry, directions
from processing.models import Lambert
from simulator.devices import SimulatedAxisGroup, SimulatedLight, SimulatedPhotocell
from simulator.photocell import PhotocellModel, aperture_integral, noisy_reading_a, photocurrent_a

from .sim_rig import NEAR_MIRROR, world


def test_lambert_reads_the_analytic_value_within_noise():
    rho, geo, cell = 0.6, Geometry(light_distance_m=0.5, detector_distance_m=0.3, detector_aperture_m=0.01), PhotocellModel()
    w = world(Lambert(rho), geometry=geo)
    axes, cell_dev = SimulatedAxisGroup(w), SimulatedPhotocell(w, cell)
    axes.move({"light_azimuth": 0.0, "light_zenith": 40.0, "detector_azimuth": 180.0, "detector_zenith": 30.0}, 60.0)
    e = w.lamp.intensity_w_sr / geo.light_distance_m**2
    expected = (rho / np.pi * e * np.cos(np.radians(40)) * geo.detector_solid_angle_sr * cell.view_area_m2
                * cell.responsivity_a_per_w + cell.dark_current_a)
    readings = np.array([cell_dev.read(1.0).value for _ in range(200)])
    sigma = np.sqrt(1.602e-19 * expected / cell.integration_s + cell.read_noise_a**2)
    assert abs(readings.mean() - expected) < 4 * sigma / np.sqrt(200)
    assert readings.std() == pytest.approx(sigma, rel=0.2)


def _fine_aperture_integral(model, wi, wo, alpha, n=1200):
    # brute force on a fine Cartesian grid of the aperture's tangent plane
    u = np.linspace(-np.tan(alpha), np.tan(alpha), n)
    U, V = np.meshgrid(u, u, indexing="ij")
    inside = U**2 + V**2 <= np.tan(alpha) ** 2
    t = np.cross(wo, [0, 0, 1.0])
    t /= np.linalg.norm(t)
    b = np.cross(wo, t)
    d = wo + U[..., None] * t + V[..., None] * b
    norm = np.linalg.norm(d, axis=-1)
    d /= norm[..., None]
    jac = 1.0 / norm**3  # dω = dA cosθ / r² on the plane at unit distance
    du = u[1] - u[0]
    return float(np.sum(np.where(inside, model.eval(wi, d) * jac, 0.0)) * du * du)


def test_near_mirror_lobe_is_averaged_over_the_aperture():
    geo = Geometry(detector_distance_m=0.3, detector_aperture_m=0.006)
    alpha = geo.detector_half_angle_rad
    wi = directions(0.0, 35.0)
    for off in (0.0, 0.3, 0.6):  # degrees off the mirror direction, within and beyond the lobe
        wo = directions(180.0, 35.0 + off)
        quad = float(aperture_integral(NEAR_MIRROR, wi, wo, alpha, nodes=(24, 48)))
        fine = _fine_aperture_integral(NEAR_MIRROR, wi, wo, alpha)
        assert quad == pytest.approx(fine, rel=5e-3, abs=1e-9)
    # the point sample through the aperture would be far off at the peak
    point = float(NEAR_MIRROR.eval(wi, directions(180.0, 35.0))) * geo.detector_solid_angle_sr
    assert point > 1.5 * float(aperture_integral(NEAR_MIRROR, wi, directions(180.0, 35.0), alpha, nodes=(24, 48)))


def test_same_seed_same_configuration_same_reading_in_any_order():
    cell = PhotocellModel()
    configs = [(0.0, 30.0, 180.0, 30.0), (10.0, 50.0, 150.0, 20.0), (0.0, 60.0, 90.0, 45.0)]

    def measure(order):
        w = world(seed=7)
        axes, pc = SimulatedAxisGroup(w), SimulatedPhotocell(w, cell)
        out = {}
        for i in order:
            p_i, t_i, p_o, t_o = configs[i]
            axes.move({"light_azimuth": p_i, "light_zenith": t_i, "detector_azimuth": p_o, "detector_zenith": t_o}, 60.0)
            out[i] = (pc.read().value, pc.read().value)
        return out

    a, b = measure([0, 1, 2]), measure([2, 0, 1, 0])
    assert a == {k: b[k] for k in a}
    assert a[0][0] != a[0][1]  # repeats differ
    # the vectorized path gives the very same numbers
    w = world(seed=7)
    e = w.irradiance_w_m2()
    c = np.array(configs).T
    mean = photocurrent_a(w.sample.model, w.geometry, cell, *c, e)
    vec, _, _ = noisy_reading_a(mean, cell, 7, *c, index=0)
    assert list(vec) == [a[i][0] for i in range(3)]
    other, _, _ = noisy_reading_a(mean, cell, 8, *c, index=0)
    assert not np.array_equal(other, vec)


def test_dark_reading_is_dark_current_and_range_quantized():
    w = world()
    light, pc = SimulatedLight(w), SimulatedPhotocell(w)
    light.off()
    r = pc.read()
    assert r.meta["range_a"] == 2e-9 and not r.meta["light_on"]
    assert abs(r.value - 2e-13) < 1e-12
    assert (r.value / (2e-9 / 200_000)) == pytest.approx(round(r.value / (2e-9 / 200_000)))


def test_over_range_and_timeout_are_errors():
    w = world()
    pc = SimulatedPhotocell(w, PhotocellModel(range_a=2e-9, view_area_m2=1.0))
    with pytest.raises(OverRangeError, match="over range"):
        pc.read()
    with pytest.raises(DeviceTimeoutError, match="takes 0.025 s"):
        SimulatedPhotocell(w).read(timeout_s=0.01)


def test_lamp_drift_and_warmup():
    from simulator.devices import LampModel

    w = world(lamp=LampModel(drift_per_hour=0.05, warmup_deficit=0.1, warmup_tau_s=10.0))
    light = SimulatedLight(w)
    light.off()
    light.on()
    e0 = w.irradiance_w_m2()
    assert e0 == pytest.approx(0.9 / 0.5**2)
    w.clock.advance(3600.0)
    assert w.irradiance_w_m2() == pytest.approx(1.05 / 0.5**2, rel=1e-6)


def test_always_on_light_cannot_be_switched_off():
    from drivers.errors import DeviceError

    with pytest.raises(DeviceError, match="cannot be switched off"):
        SimulatedLight(world(), switchable=False).off()


def test_detector_head_shadows_the_sample_below_min_separation():
    w = world(geometry=Geometry(min_separation_deg=5.0))
    axes, pc = SimulatedAxisGroup(w), SimulatedPhotocell(w)
    axes.move({"light_azimuth": 0.0, "light_zenith": 30.0, "detector_azimuth": 0.0, "detector_zenith": 33.0}, 60.0)
    assert abs(pc.read().value - pc.cell.dark_current_a) < 1e-12
    axes.move({"detector_zenith": 36.0}, 60.0)
    assert pc.read().value > 1e-10
