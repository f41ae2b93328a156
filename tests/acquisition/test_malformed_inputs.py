"""Malformed inputs, table-driven: campaign files, rig files, flags, folders, journals and
calibration files that ``gonio`` must refuse.

The bar: every one refused in one line on stderr that names the file, the key or the flag,
exit code 2 (1 for a device that is not there), no traceback, and nothing written — the
folder's tree and every file's bytes as they were, no output folder made. Each case runs
through ``acquisition.cli.main`` in-process; one test loops over them all and reports every
failing case at once.
"""

from __future__ import annotations

import contextlib
import io
import socket
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from acquisition.cli import main

ROOT = Path(__file__).resolve().parents[2]
DEMO_RIG = (ROOT / "acquisition" / "defaults" / "demo_rig.toml").read_text()
BENCH_RIG = (ROOT / "examples" / "bench_rig.toml").read_text()

CAMPAIGN = """\
[campaign]
name = "malformed"
seed = 1

[grid]
resolution = 2
max_zenith_deg = 60.0

[symmetry]
isotropic = true
reciprocal = true

[capture]
exposures_s = [0.02]
repeats = 1

[reference]
dark_every = 10
white_every_s = 600
white_reflectance = 0.99
white_config_deg = [0.0, 10.0, 180.0, 30.0]
"""
ADAPTIVE = CAMPAIGN.replace("[grid]\nresolution = 2\n", '[design]\nkind = "adaptive"\nbudget_h = 0.1\n\n[grid]\n')
HALF_DIFF = CAMPAIGN.replace("[grid]\nresolution = 2\n", '[design]\nkind = "half-diff"\ntheta_h_steps = 2\n'
                                                         'theta_d_steps = 2\nphi_d_steps = 2\n\n[grid]\n')
NEWPORT = BENCH_RIG.replace('driver = "keithley6485"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\nnplc = 1.0',
                            'driver = "newport1830c"\nport = "/dev/ttyUSB1"\nbaudrate = 9600')


def edit(text: str, old: str, new: str) -> str:
    assert old in text, f"the case's base text has no {old!r}"
    return text.replace(old, new, 1)


@dataclass
class Case:
    label: str
    argv: list[str]
    names: tuple[str, ...]  # what the line must name ({d}: the case's folder, {b}: the shared one)
    files: dict[str, str | bytes] = field(default_factory=dict)
    code: int = 2


def campaign_case(label, text, *names, command="run"):
    """``text`` as the campaign of a dry run (or a plan) on the demo rig."""
    argv = ["run", "{d}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out", "--simulate"] if command == "run" \
        else ["plan", "{d}/c.toml", "--rig", "{b}/rig.toml"]
    return Case(label, argv, ("{d}/c.toml", *names), {"c.toml": text})


def rig_case(label, text, *names, command="run"):
    """``text`` as the rig of a dry run (or a plan) of the base campaign."""
    argv = ["run", "{b}/c.toml", "--rig", "{d}/r.toml", "--out", "{d}/out", "--simulate"] if command == "run" \
        else ["plan", "{b}/c.toml", "--rig", "{d}/r.toml"]
    return Case(label, argv, ("{d}/r.toml", *names), {"r.toml": text})


def flag_case(label, argv, *names, files=None, code=2):
    return Case(label, argv, names, files or {}, code)


C, R, K = CAMPAIGN, DEMO_RIG, BENCH_RIG
RUN = "{b}/run"
CASES = [
    # -- campaign files: unknown keys (named with the table and the key they resemble) ------
    campaign_case("unknown key in [campaign]", edit(C, "seed = 1", "seed = 1\ncolour = 'red'"), "campaign.colour"),
    campaign_case("budget_hours for budget_h", edit(ADAPTIVE, "budget_h = 0.1", "budget_hours = 0.1"),
                  "design.budget_hours", "unknown key", "budget_h?"),
    campaign_case("misspelt table [gird]", edit(C, "[grid]", "[gird]"), "gird", "unknown key", "grid?"),
    campaign_case("misspelt resolution", edit(C, "resolution = 2", "resolutoin = 2"), "grid.resolutoin", "resolution?"),
    campaign_case("misspelt isotropic", edit(C, "isotropic = true", "isotropc = true"), "symmetry.isotropc", "isotropic?"),
    campaign_case("misspelt repeats", edit(C, "repeats = 1", "repeat = 1"), "capture.repeat", "repeats?"),
    campaign_case("misspelt dark_every", edit(C, "dark_every = 10", "dark_evry = 10"), "reference.dark_evry", "dark_every?"),
    campaign_case("unknown key in [scan]", C + '\n[scan]\nmode = "fly"\nspeed_deg_s = 3\n', "scan.speed_deg_s"),
    campaign_case("misspelt theta_h_steps", edit(HALF_DIFF, "theta_h_steps", "theta_hsteps"), "design.theta_hsteps",
                  "theta_h_steps?"),
    # -- campaign files: values -------------------------------------------------------------
    campaign_case("blank name", edit(C, 'name = "malformed"', 'name = " "'), "campaign.name"),
    campaign_case("negative seed", edit(C, "seed = 1", "seed = -1"), "campaign.seed"),
    campaign_case("resolution 0", edit(C, "resolution = 2", "resolution = 0"), "grid.resolution"),
    campaign_case("resolution 300", edit(C, "resolution = 2", "resolution = 300"), "grid.resolution"),
    campaign_case("resolution a string", edit(C, "resolution = 2", 'resolution = "2"'), "grid.resolution"),
    campaign_case("zenith limit 95", edit(C, "max_zenith_deg = 60.0", "max_zenith_deg = 95.0"), "grid.max_zenith_deg"),
    campaign_case("resolution and lists", edit(C, "resolution = 2", "resolution = 2\ntheta_i_deg = [10]"),
                  "grid.theta_i_deg"),
    campaign_case("three of four lists", edit(C, "resolution = 2\nmax_zenith_deg = 60.0",
                                              "theta_i_deg = [10]\nphi_i_deg = [0]\ntheta_o_deg = [20]"),
                  "grid.phi_o_deg"),
    campaign_case("zenith 95 in a list", edit(C, "resolution = 2\nmax_zenith_deg = 60.0",
                                              "theta_i_deg = [95]\nphi_i_deg = [0]\ntheta_o_deg = [20]\n"
                                              "phi_o_deg = [180]"), "grid.theta_i_deg"),
    campaign_case("an angle twice", edit(C, "resolution = 2\nmax_zenith_deg = 60.0",
                                         "theta_i_deg = [10, 10]\nphi_i_deg = [0]\ntheta_o_deg = [20]\n"
                                         "phi_o_deg = [180]"), "grid.theta_i_deg"),
    campaign_case("no exposures", edit(C, "exposures_s = [0.02]", "exposures_s = []"), "capture.exposures_s"),
    campaign_case("an exposure twice", edit(C, "exposures_s = [0.02]", "exposures_s = [0.02, 0.02]"),
                  "capture.exposures_s"),
    campaign_case("negative exposure", edit(C, "exposures_s = [0.02]", "exposures_s = [-1]"), "capture.exposures_s"),
    campaign_case("repeats 0", edit(C, "repeats = 1", "repeats = 0"), "capture.repeats"),
    campaign_case("negative dark_every", edit(C, "dark_every = 10", "dark_every = -1"), "reference.dark_every"),
    campaign_case("negative white_every_s", edit(C, "white_every_s = 600", "white_every_s = -5"),
                  "reference.white_every_s"),
    campaign_case("reflectance 1.5", edit(C, "white_reflectance = 0.99", "white_reflectance = 1.5"),
                  "reference.white_reflectance"),
    campaign_case("white config of three", edit(C, "[0.0, 10.0, 180.0, 30.0]", "[0.0, 10.0, 180.0]"),
                  "reference.white_config_deg"),
    campaign_case("white config zenith 100", edit(C, "[0.0, 10.0, 180.0, 30.0]", "[0.0, 100.0, 180.0, 30.0]"),
                  "reference.white_config_deg"),
    campaign_case("white config out of reach", edit(C, "[0.0, 10.0, 180.0, 30.0]", "[0.0, 89.0, 180.0, 30.0]"),
                  "reference.white_config_deg"),
    campaign_case("unknown white_mode", edit(C, "white_reflectance = 0.99", 'white_reflectance = 0.99\nwhite_mode = "robot"'),
                  "reference.white_mode"),
    campaign_case("isotropic a string", edit(C, "isotropic = true", 'isotropic = "yes"'), "symmetry.isotropic"),
    campaign_case("unknown design kind", edit(ADAPTIVE, 'kind = "adaptive"', 'kind = "sobol"'), "design.kind"),
    campaign_case("odd phi_d_steps, reciprocal", edit(HALF_DIFF, "phi_d_steps = 2", "phi_d_steps = 3"),
                  "design.phi_d_steps"),
    campaign_case("half-diff without theta_h_steps", edit(HALF_DIFF, "theta_h_steps = 2\n", ""), "design.theta_h_steps"),
    campaign_case("half-diff with a resolution", edit(HALF_DIFF, "max_zenith_deg = 60.0", "max_zenith_deg = 60.0\nresolution = 4"),
                  "grid.resolution"),
    campaign_case("adaptive budget 0", edit(ADAPTIVE, "budget_h = 0.1", "budget_h = 0"), "design.budget_h"),
    campaign_case("adaptive target_error 2", edit(ADAPTIVE, "budget_h = 0.1", "budget_h = 0.1\ntarget_error = 2"),
                  "design.target_error"),
    campaign_case("adaptive pilot_steps 1", edit(ADAPTIVE, "budget_h = 0.1", "budget_h = 0.1\npilot_steps = 1"),
                  "design.pilot_steps"),
    campaign_case("adaptive key in uniform", edit(C, "seed = 1", "seed = 1\n\n[design]\nbudget_h = 1"), "design.budget_h"),
    campaign_case("unknown scan mode", C + '\n[scan]\nmode = "zigzag"\n', "scan.mode"),
    campaign_case("fly velocity and smear", C + '\n[scan]\nmode = "fly"\nvelocity_deg_s = 5\nmax_smear_deg = 0.5\n',
                  "scan.max_smear_deg"),
    campaign_case("smear in stop-and-go", C + '\n[scan]\nmode = "stop-and-go"\nmax_smear_deg = 0.5\n', "scan.max_smear_deg"),
    campaign_case("no [campaign]", edit(C, '[campaign]\nname = "malformed"\nseed = 1\n', ""), "campaign"),
    campaign_case("not TOML", edit(C, "[grid]", "[grid"), "not valid TOML"),
    campaign_case("a key twice", edit(C, "seed = 1", "seed = 1\nseed = 2"), "not valid TOML"),
    campaign_case("not UTF-8", b"[campaign]\nname = \"caf\xe9\"\n", "not UTF-8"),
    campaign_case("bad value, planned", edit(C, "repeats = 1", "repeats = 0"), "capture.repeats", command="plan"),
    flag_case("campaign file missing", ["run", "{d}/none.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out", "--simulate"],
              "{d}/none.toml", "not found"),
    flag_case("campaign is a folder", ["run", "{b}/run", "--rig", "{b}/rig.toml", "--out", "{d}/out", "--simulate"],
              "{b}/run", "folder"),
    # -- rig files: unknown keys -------------------------------------------------------------
    rig_case("misspelt settle_s", edit(R, "settle_s = 0.2", "settle = 0.2"), "rig.settle", "settle_s?"),
    rig_case("misspelt bus driver", edit(R, 'driver = "simulated"', 'drivr = "simulated"'), "bus.main.drivr", "driver?"),
    rig_case("misspelt axis", edit(R, "[axes.light_zenith]", "[axes.light_zenit]"), "axes.light_zenit", "light_zenith?"),
    rig_case("misspelt park_deg", edit(R, "park_deg = 10.0", "park = 10.0"), "axes.light_zenith.park", "park_deg?"),
    rig_case("misspelt geometry key", edit(R, "min_separation_deg", "min_separation"), "geometry.min_separation",
             "min_separation_deg?"),
    rig_case("another driver's option", edit(R, '[detector]\ndriver = "simulated"', '[detector]\ndriver = "simulated"\nnplc = 1'),
             "detector.nplc", "unknown key"),
    rig_case("misspelt light option", edit(R, "drift_per_hour", "drift_per_hr"), "light.drift_per_hr", "drift_per_hour?"),
    rig_case("misspelt table [detectr]", edit(R, "[detector]", "[detectr]"), "detectr", "detector?"),
    rig_case("misspelt sample parameter", edit(R, "roughness = 0.25", "roughnes = 0.25"), "sample.roughnes", "roughness?"),
    # -- rig files: values ------------------------------------------------------------------
    rig_case("light distance 600 (mm?)", edit(R, "light_distance_m = 0.5", "light_distance_m = 600"),
             "geometry.light_distance_m", "mm"),
    rig_case("detector distance 300", edit(R, "detector_distance_m = 0.3", "detector_distance_m = 300"),
             "geometry.detector_distance_m"),
    rig_case("aperture 4 (mm?)", edit(R, "detector_aperture_m = 0.004", "detector_aperture_m = 4"),
             "geometry.detector_aperture_m"),
    rig_case("aperture wider than distance", edit(R, "detector_aperture_m = 0.004", "detector_aperture_m = 0.35"),
             "geometry.detector_aperture_m"),
    rig_case("negative distance", edit(R, "light_distance_m = 0.5", "light_distance_m = -0.5"), "geometry.light_distance_m"),
    rig_case("separation 200", edit(R, "min_separation_deg = 5.0", "min_separation_deg = 200.0"),
             "geometry.min_separation_deg"),
    rig_case("zenith limit 0", edit(R, "max_zenith_deg = 85.0", "max_zenith_deg = 0"), "geometry.max_zenith_deg"),
    rig_case("unknown kinematics", edit(R, 'kinematics = "two-arm"', 'kinematics = "three-arm"'), "rig.kinematics"),
    rig_case("negative settle_s", edit(R, "settle_s = 0.2", "settle_s = -1"), "rig.settle_s"),
    rig_case("min above max", edit(R, "min_deg = -85.0\nmax_deg = 85.0", "min_deg = 85.0\nmax_deg = -85.0"),
             "axes.light_zenith.min_deg"),
    rig_case("park outside the limits", edit(R, "park_deg = 10.0", "park_deg = 90.0"), "axes.light_zenith.park_deg"),
    rig_case("id 300", edit(R, "id = 2\n", "id = 300\n"), "axes.light_zenith.id"),
    rig_case("an id twice", edit(R, "id = 2\n", "id = 1\n"), "axes.light_zenith.id"),
    rig_case("unknown servo model", edit(R, 'model = "XM430-W350"', 'model = "XQ999"'), "axes.light_azimuth.model"),
    rig_case("axis on a missing bus", edit(R, 'bus = "main"\nid = 4', 'bus = "aux"\nid = 4'), "axes.detector_zenith.bus"),
    rig_case("kinematics without its joint", edit(R, 'kinematics = "two-arm"', 'kinematics = "rotating-sample"'), "axes"),
    rig_case("velocity 0", edit(R, "max_velocity_deg_s = 45.0", "max_velocity_deg_s = 0"),
             "axes.light_zenith.max_velocity_deg_s"),
    rig_case("gear ratio 0", edit(R, "id = 1\n", "id = 1\ngear_ratio = 0\n"), "axes.light_azimuth.gear_ratio"),
    rig_case("unknown on_close", edit(R, "id = 1\n", 'id = 1\non_close = "explode"\n'), "axes.light_azimuth.on_close"),
    rig_case("Dynamixel baud 12345", edit(R, 'driver = "simulated"', 'driver = "simulated"\nbaudrate = 12345'),
             "bus.main.baudrate"),
    rig_case("changer without its axis", R + "\n[changer]\nsample_deg = 0.0\nwhite_deg = 90.0\n", "changer"),
    rig_case("unknown sample model", edit(R, 'model = "CookTorrance"', 'model = "Cook"'), "sample.model"),
    rig_case("negative sample seed", edit(R, "seed = 1", "seed = -1"), "sample.seed"),
    rig_case("collision on no joint", R + "\n[[geometry.collision]]\nelbow = [0, 10]\n", "geometry.collision[0].elbow"),
    rig_case("collision on a misspelt joint", R + "\n[[geometry.collision]]\nlight_zenit = [70, 90]\n",
             "geometry.collision[0].light_zenit", "light_zenith?"),
    rig_case("collision range reversed", R + "\n[[geometry.collision]]\nlight_zenith = [90, 70]\n",
             "geometry.collision[0].light_zenith"),
    rig_case("collision around park", R + "\n[[geometry.collision]]\nlight_zenith = [0, 20]\n", "geometry.collision"),
    rig_case("unknown detector driver", edit(R, '[detector]\ndriver = "simulated"', '[detector]\ndriver = "keithley2000"'),
             "detector.driver"),
    rig_case("unknown light driver", edit(R, '[light]\ndriver = "simulated"', '[light]\ndriver = "laser"'), "light.driver"),
    rig_case("negative current range", edit(R, '[detector]\ndriver = "simulated"', '[detector]\ndriver = "simulated"\nrange = -1'),
             "detector.range"),
    rig_case("bad sample, planned", edit(R, 'model = "CookTorrance"', 'model = "Cook"'), "sample.model", command="plan"),
    rig_case("Keithley at 115200", edit(K, "baudrate = 9600\nnplc", "baudrate = 115200\nnplc"), "detector.baudrate", "57600"),
    rig_case("Keithley nplc 100", edit(K, "nplc = 1.0", "nplc = 100"), "detector.nplc", "50"),
    rig_case("Keithley nplc 0", edit(K, "nplc = 1.0", "nplc = 0"), "detector.nplc"),
    rig_case("mains 55 Hz", edit(K, "nplc = 1.0", "nplc = 1.0\nline_frequency_hz = 55"), "detector.line_frequency_hz"),
    rig_case("Keithley range a word", edit(K, "nplc = 1.0", 'nplc = 1.0\nrange = "fast"'), "detector.range"),
    rig_case("meter timeout 0", edit(K, "nplc = 1.0", "nplc = 1.0\ntimeout_s = 0"), "detector.timeout_s"),
    rig_case("detector on the bus's port", edit(K, 'port = "/dev/ttyUSB1"', 'port = "/dev/ttyUSB0"'),
             "detector.port", "/dev/ttyUSB0", "bus.main"),
    rig_case("two buses on one port", K + '\n[bus.aux]\nport = "/dev/ttyUSB0"\nbaudrate = 57600\n',
             "bus.aux.port", "bus.main"),
    rig_case("light on the meter's port", edit(K, 'port = "/dev/ttyUSB2"', 'port = "/dev/ttyUSB1"'), "light.port", "detector"),
    rig_case("bus without a port", edit(K, 'port = "/dev/ttyUSB0"\n', ""), "bus.main.port"),
    rig_case("shutter baud 12345", edit(K, 'port = "/dev/ttyUSB2"', 'port = "/dev/ttyUSB2"\nbaudrate = 12345'),
             "light.baudrate"),
    rig_case("Newport at 19200", edit(NEWPORT, "baudrate = 9600", "baudrate = 19200"), "detector.baudrate", "9600"),
    rig_case("Newport period 40 s", edit(NEWPORT, "baudrate = 9600", "baudrate = 9600\nsample_period_s = 40"),
             "detector.sample_period_s"),
    flag_case("rig file missing", ["plan", "{b}/c.toml", "--rig", "{d}/none.toml"], "{d}/none.toml", "not found"),
    # -- flags --------------------------------------------------------------------------------
    flag_case("process --resolution 0", ["process", RUN, "--resolution", "0"], "--resolution", "expected an integer", "got 0"),
    flag_case("process --resolution abc", ["process", RUN, "--resolution", "abc"], "--resolution"),
    flag_case("process --terms 0", ["process", RUN, "--terms", "0"], "--terms"),
    flag_case("process --target-error 0", ["process", RUN, "--target-error", "0"], "--target-error"),
    flag_case("process --target-error 1.5", ["process", RUN, "--target-error", "1.5"], "--target-error"),
    flag_case("process --terms and --target-error", ["process", RUN, "--terms", "2", "--target-error", "0.1"],
              "--target-error"),
    flag_case("process --stride 0", ["process", RUN, "--stride", "0"], "--stride"),
    flag_case("process --merl 1,2", ["process", RUN, "--merl", "1,2"], "--merl"),
    flag_case("process --method bogus", ["process", RUN, "--method", "bogus"], "--method"),
    flag_case("process --white missing", ["process", RUN, "--white", "{d}/none.toml"], "{d}/none.toml"),
    flag_case("process unknown flag", ["process", RUN, "--no-such-flag"], "--no-such-flag"),
    flag_case("run --speed -1", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out", "--simulate",
                                 "--speed", "-1"], "--speed"),
    flag_case("run --speed without --simulate", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out",
                                                 "--speed", "2"], "--speed"),
    flag_case("run --monitor 70000", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out", "--simulate",
                                      "--monitor", "70000"], "--monitor"),
    flag_case("run without --out", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--simulate"], "--out"),
    flag_case("tradeoff --reference-resolution 1", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml",
                                                    "--reference-resolution", "1"], "--reference-resolution"),
    flag_case("tradeoff --validation-pairs 10", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml",
                                                 "--validation-pairs", "10"], "--validation-pairs"),
    flag_case("tradeoff --max-samples 0", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml", "--max-samples", "0"],
              "--max-samples"),
    flag_case("tradeoff --resolutions a,b", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml", "--resolutions", "a,b"],
              "--resolutions"),
    flag_case("tradeoff --half-diff-steps 0", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml",
                                               "--half-diff-steps", "0"], "--half-diff-steps"),
    flag_case("tradeoff --adaptive-budgets -1", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml",
                                                 "--adaptive-budgets", "-1"], "--adaptive-budgets"),
    flag_case("tradeoff --sample missing", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml", "--sample",
                                            "{d}/none.toml"], "{d}/none.toml"),
    flag_case("tradeoff --sample without [sample]", ["tradeoff", "{b}/c.toml", "--rig", "{b}/rig.toml", "--sample",
                                                     "{d}/s.toml"], "{d}/s.toml", files={"s.toml": "[material]\nx = 1\n"}),
    flag_case("tradeoff campaign missing", ["tradeoff", "{d}/none.toml", "--rig", "{b}/rig.toml"], "{d}/none.toml"),
    flag_case("read --n 0", ["read", "--rig", "{b}/rig.toml", "--n", "0"], "--n", "integer >= 1"),
    flag_case("read --timeout-s 0", ["read", "--rig", "{b}/rig.toml", "--timeout-s", "0"], "--timeout-s"),
    flag_case("read --light dim", ["read", "--rig", "{b}/rig.toml", "--light", "dim"], "--light"),
    flag_case("move --timeout-s -1", ["move", "--rig", "{b}/rig.toml", "light_zenith=30", "--timeout-s", "-1"],
              "--timeout-s"),
    flag_case("move an axis twice", ["move", "--rig", "{b}/rig.toml", "light_zenith=30", "light_zenith=40"],
              "light_zenith", "twice"),
    flag_case("move an unknown axis", ["move", "--rig", "{b}/rig.toml", "elbow=3"], "elbow", "{b}/rig.toml"),
    flag_case("move to a word", ["move", "--rig", "{b}/rig.toml", "light_zenith=high"], "light_zenith=high"),
    flag_case("move to nan", ["move", "--rig", "{b}/rig.toml", "light_zenith=nan"], "light_zenith=nan"),
    flag_case("move outside the limits", ["move", "--rig", "{b}/rig.toml", "light_zenith=120"], "light_zenith", "limits"),
    flag_case("move without =", ["move", "--rig", "{b}/rig.toml", "light_zenith"], "light_zenith", "AXIS=DEG"),
    flag_case("park --timeout-s 0", ["park", "--rig", "{b}/rig.toml", "--timeout-s", "0"], "--timeout-s"),
    flag_case("monitor --port 70000", ["monitor", RUN, "--port", "70000"], "--port"),
    flag_case("monitor --port -1", ["monitor", RUN, "--port", "-1"], "--port"),
    flag_case("monitor a missing folder", ["monitor", "{d}/nothing"], "{d}/nothing"),
    flag_case("emulate --duration-s 0", ["emulate", "--rig", "{b}/bench.toml", "--write-rig", "{d}/e.toml",
                                         "--duration-s", "0"], "--duration-s"),
    flag_case("emulate into a missing folder", ["emulate", "--rig", "{b}/bench.toml", "--write-rig", "{d}/no/e.toml"],
              "--write-rig"),
    flag_case("white --reflectance 99", ["calibrate", "radiometric", "white", "--reflectance", "99"], "--reflectance",
              "(0, 1]", "99"),
    flag_case("white --reflectance 0", ["calibrate", "radiometric", "white", "--reflectance", "0"], "--reflectance"),
    flag_case("white --reflectance a word", ["calibrate", "radiometric", "white", "--reflectance", "high"],
              "--reflectance"),
    flag_case("white --reflectance and --table", ["calibrate", "radiometric", "white", "--reflectance", "0.9",
                                                  "--table", "{d}/t.csv"], "--table"),
    flag_case("white --rig without --campaign", ["calibrate", "radiometric", "white", "--reflectance", "0.9",
                                                 "--rig", "{b}/rig.toml"], "--campaign"),
    flag_case("zero --step-deg 0", ["calibrate", "zero", "--rig", "{b}/rig.toml", "--out", "{d}/z.toml", "--simulate",
                                    "--step-deg", "0"], "--step-deg"),
    flag_case("zero --readings 0", ["calibrate", "zero", "--rig", "{b}/rig.toml", "--out", "{d}/z.toml", "--simulate",
                                    "--readings", "0"], "--readings"),
    flag_case("zero --zeniths a,b", ["calibrate", "zero", "--rig", "{b}/rig.toml", "--out", "{d}/z.toml", "--simulate",
                                     "--zeniths", "a,b"], "--zeniths"),
    flag_case("zero --zeniths 95", ["calibrate", "zero", "--rig", "{b}/rig.toml", "--out", "{d}/z.toml", "--simulate",
                                    "--zeniths", "20,95"], "--zeniths"),
    flag_case("zero error on no joint", ["calibrate", "zero", "--rig", "{b}/rig.toml", "--out", "{d}/z.toml",
                                         "--simulate", "--simulate-zero-error", "elbow=1"], "--simulate-zero-error"),
    flag_case("camera --square-m 0", ["calibrate", "camera", "{d}/v.png", "--board", "7x5", "--square-m", "0",
                                      "--marker-m", "0.02"], "--square-m"),
    flag_case("camera --min-views 2", ["calibrate", "camera", "{d}/v.png", "--board", "7x5", "--square-m", "0.03",
                                       "--marker-m", "0.02", "--min-views", "2"], "--min-views"),
    flag_case("camera --reject-factor 0.5", ["calibrate", "camera", "{d}/v.png", "--board", "7x5", "--square-m", "0.03",
                                             "--marker-m", "0.02", "--reject-factor", "0.5"], "--reject-factor"),
    flag_case("pose --detector-theta 95", ["calibrate", "pose", "{d}/p.png", "--camera", "{b}/white.toml",
                                           "--detector-theta", "95"], "--detector-theta"),
    flag_case("pose --detector-phi a word", ["calibrate", "pose", "{d}/p.png", "--camera", "{b}/white.toml",
                                             "--detector-phi", "north"], "--detector-phi"),
    flag_case("dark --frames 0", ["calibrate", "radiometric", "dark", "--rig", "{b}/rig.toml", "--simulate",
                                  "--frames", "0"], "--frames"),
    flag_case("dark --max-level 2", ["calibrate", "radiometric", "dark", "--rig", "{b}/rig.toml", "--simulate",
                                     "--max-level", "2"], "--max-level"),
    flag_case("dark --exposures a", ["calibrate", "radiometric", "dark", "--rig", "{b}/rig.toml", "--simulate",
                                     "--exposures", "a"], "--exposures"),
    flag_case("dark --readings 1", ["calibrate", "radiometric", "dark", "--rig", "{b}/rig.toml", "--simulate",
                                    "--readings", "1"], "--readings"),
    flag_case("dark without a source", ["calibrate", "radiometric", "dark"], "--rig"),
    flag_case("dark --simulate without --rig", ["calibrate", "radiometric", "dark", "{d}/d.csv", "--simulate"],
              "--simulate", files={"d.csv": "reading\n1e-12\n2e-12\n3e-12\n"}),
    flag_case("linearity --roi-fraction 0", ["calibrate", "radiometric", "linearity", "--csv", "{d}/l.csv",
                                             "--roi-fraction", "0"], "--roi-fraction"),
    flag_case("linearity --tolerance 1", ["calibrate", "radiometric", "linearity", "--csv", "{d}/l.csv",
                                          "--tolerance", "1"], "--tolerance"),
    flag_case("flat --degree -1", ["calibrate", "radiometric", "flat", "{d}/f.npy", "--degree", "-1"], "--degree"),
    flag_case("flat --exposure 0", ["calibrate", "radiometric", "flat", "--rig", "{b}/rig.toml", "--simulate",
                                    "--exposure", "0"], "--exposure"),
    flag_case("drift --roi-fraction 1.5", ["calibrate", "radiometric", "drift", RUN, "--roi-fraction", "1.5"],
              "--roi-fraction"),
    flag_case("drift --model cubic", ["calibrate", "radiometric", "drift", RUN, "--model", "cubic"], "--model"),
    flag_case("calibrate unknown kind", ["calibrate", "tilt"], "tilt"),
    flag_case("unknown command", ["frobnicate"], "frobnicate"),
    flag_case("status with DIR and --rig", ["status", RUN, "--rig", "{b}/rig.toml"], "--rig"),
    flag_case("plan --out into a missing folder", ["plan", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out",
                                                   "{d}/no/plan.json"], "--out", "{d}/no"),
    # -- folders and journals -----------------------------------------------------------------
    flag_case("export a folder without journal", ["export", "{d}", "--csv", "{d}/x.csv"], "{d}", "journal"),
    flag_case("export --csv into a missing folder", ["export", RUN, "--csv", "{d}/no/x.csv"], "--csv", "{d}/no",
              "does not exist"),
    flag_case("export --csv a folder", ["export", RUN, "--csv", "{d}"], "--csv", "{d}", "folder"),
    flag_case("status of a folder without journal", ["status", "{d}"], "{d}", "journal"),
    flag_case("status of an empty journal", ["status", "{b}/empty"], "{b}/empty/journal.sqlite", "empty", "--new-run"),
    flag_case("export an empty journal", ["export", "{b}/empty", "--csv", "{d}/x.csv"], "{b}/empty/journal.sqlite",
              "empty"),
    flag_case("process an empty journal", ["process", "{b}/empty"], "{b}/empty/journal.sqlite", "empty"),
    flag_case("run into an empty journal", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{b}/empty",
                                            "--simulate"], "{b}/empty/journal.sqlite", "empty", "--new-run"),
    flag_case("status of a garbage journal", ["status", "{b}/garbage"], "{b}/garbage/journal.sqlite"),
    flag_case("process a folder without journal", ["process", "{d}"], "{d}", "journal"),
    flag_case("report without products", ["report", RUN], RUN),
    flag_case("run into another campaign's folder", ["run", "{d}/c.toml", "--rig", "{b}/rig.toml", "--out", RUN,
                                                     "--simulate"], RUN, "--new-run",
              files={"c.toml": edit(C, 'name = "malformed"', 'name = "another"')}),
    flag_case("drift of a folder without journal", ["calibrate", "radiometric", "drift", "{d}"], "{d}"),
    flag_case("dark of a journal that is not there", ["calibrate", "radiometric", "dark", "--journal", "{d}"], "{d}"),
    # -- calibration files -----------------------------------------------------------------------
    flag_case("run --calibration missing", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out",
                                            "--simulate", "--calibration", "{d}/none.toml"], "{d}/none.toml"),
    flag_case("run --calibration without header", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out",
                                                   "--simulate", "--calibration", "{d}/cal.toml"],
              "{d}/cal.toml", "calibration", files={"cal.toml": "[white]\nreflectance = 0.99\n"}),
    flag_case("run --calibration edited", ["run", "{b}/c.toml", "--rig", "{b}/rig.toml", "--out", "{d}/out",
                                           "--simulate", "--calibration", "{b}/edited.toml"], "{b}/edited.toml", "id"),
    flag_case("process --white of another kind", ["process", RUN, "--white", "{b}/dark.toml"], "{b}/dark.toml"),
    flag_case("pose --camera a white calibration", ["calibrate", "pose", "{d}/p.png", "--camera", "{b}/white.toml"],
              "{b}/white.toml", "camera"),
    flag_case("white --table missing", ["calibrate", "radiometric", "white", "--table", "{d}/none.csv"], "{d}/none.csv"),
    flag_case("white --table bad header", ["calibrate", "radiometric", "white", "--table", "{d}/t.csv"], "{d}/t.csv",
              files={"t.csv": "angle,value\n10,0.99\n"}),
    flag_case("dark CSV with a word", ["calibrate", "radiometric", "dark", "{d}/d.csv"], "{d}/d.csv", "line 3",
              files={"d.csv": "reading\n1e-12\nhigh\n3e-12\n"}),
    flag_case("linearity CSV without stimulus", ["calibrate", "radiometric", "linearity", "--csv", "{d}/l.csv"],
              "{d}/l.csv", "stimulus", files={"l.csv": "reading\n1\n2\n"}),
    flag_case("flat --dark a white calibration", ["calibrate", "radiometric", "flat", "{d}/f.npy", "--dark",
                                                  "{b}/white.toml"], "{b}/white.toml"),
    flag_case("camera calibration from no image", ["calibrate", "camera", "{d}/v.png", "--board", "7x5",
                                                   "--square-m", "0.03", "--marker-m", "0.02"], "{d}/v.png"),
    # -- devices that are not there (exit 1) --------------------------------------------------
    flag_case("park on a missing bus", ["park", "--rig", "{b}/absent.toml"], "{b}/tty-absent-0", code=1),
    flag_case("read from a missing meter", ["read", "--rig", "{b}/absent.toml"], "{b}/tty-absent-1", code=1),
]


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    """The folder the cases refer to as {b}: a good rig and campaign, a finished dry run, a
    white calibration, an empty and a garbage journal, a rig whose ports are not there."""
    b = tmp_path_factory.mktemp("shared")
    (b / "rig.toml").write_text(DEMO_RIG)
    (b / "bench.toml").write_text(BENCH_RIG)
    (b / "absent.toml").write_text(BENCH_RIG.replace("/dev/ttyUSB", str(b / "tty-absent-")))
    (b / "c.toml").write_text(CAMPAIGN)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["run", str(b / "c.toml"), "--rig", str(b / "rig.toml"), "--out", str(b / "run"), "--simulate"]) == 0
        assert main(["calibrate", "radiometric", "white", "--reflectance", "0.99", "--out", str(b / "white.toml")]) == 0
        (b / "d.csv").write_text("reading\n1e-12\n2e-12\n3e-12\n4e-12\n")
        assert main(["calibrate", "radiometric", "dark", str(b / "d.csv"), "--out", str(b / "dark.toml")]) == 0
    white = (b / "white.toml").read_text()
    assert "reflectance = 0.99" in white
    (b / "edited.toml").write_text(white.replace("reflectance = 0.99", "reflectance = 0.98"))
    (b / "empty").mkdir()
    (b / "empty" / "journal.sqlite").write_bytes(b"")
    (b / "garbage").mkdir()
    (b / "garbage" / "journal.sqlite").write_bytes(b"this is not a database\n" * 200)
    return b


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every folder (None) and file (its bytes) under ``root``."""
    return {str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes()) for p in sorted(root.rglob("*"))}


def run_case(case: Case, d: Path, b: Path) -> str | None:
    """Run one case in its folder ``d`` (beside the other cases') with the shared folder
    ``b``; what is wrong with its outcome, or None."""
    fill = lambda s: s.replace("{d}", str(d)).replace("{b}", str(b))  # noqa: E731
    argv = [fill(a) for a in case.argv]
    before = {root: snapshot(root) for root in (d.parent, b)}
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except BaseException as exc:  # a case that escapes main is what this test looks for
        return f"raised {type(exc).__name__}: {exc}\n{traceback.format_exc(limit=-3)}"
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    problems = []
    if code != case.code:
        problems.append(f"exit code {code}, expected {case.code}")
    if len(lines) != 1:
        problems.append(f"{len(lines)} lines on stderr, expected 1: {lines!r}")
    text = "\n".join(lines)
    if "Traceback" in text:
        problems.append("a traceback on stderr")
    missing = [fill(n) for n in case.names if fill(n) not in text]
    if missing:
        problems.append(f"does not name {missing}: {text!r}")
    for root, was in before.items():
        now = snapshot(root)
        changed = sorted(k for k in set(was) | set(now) if was.get(k, 0) != now.get(k, 0))
        if changed:
            problems.append(f"wrote {changed} in {root}")
    return "; ".join(problems) or None


def test_there_are_at_least_103_cases_with_distinct_labels():
    assert len(CASES) >= 103
    assert len({c.label for c in CASES}) == len(CASES)


def test_every_malformed_input_is_refused_in_one_line_naming_it_and_writes_nothing(shared, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # what a command writes by default (calibrations/, gonio-tradeoff/) lands here
    failures = []
    for i, case in enumerate(CASES):
        d = tmp_path / f"case{i:03d}"
        d.mkdir()
        for name, content in case.files.items():
            (d / name).write_bytes(content if isinstance(content, bytes) else content.encode())
        problem = run_case(case, d, shared)
        if problem:
            failures.append(f"{case.label}: {problem}")
    assert not failures, f"{len(failures)} of {len(CASES)} cases:\n" + "\n".join(failures)


def test_a_monitor_port_in_use_is_named(shared, tmp_path):
    """gonio monitor, and gonio run --monitor (whose page is served by a process of its own),
    on a port another program holds: the port, in one line, and no folder left behind."""
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        for argv in (["monitor", str(shared / "run"), "--port", str(port)],
                     ["run", str(shared / "c.toml"), "--rig", str(shared / "rig.toml"), "--out", str(tmp_path / "out"),
                      "--simulate", "--monitor", str(port)]):
            err = io.StringIO()
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                code = main(argv)
            lines = err.getvalue().splitlines()
            flag = argv[-2]
            assert code == 2 and lines == [f"gonio {argv[0]}: {flag} {port}: address in use (another gonio monitor?)"], lines
    assert not (tmp_path / "out").exists()


def _quiet(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_a_byte_order_mark_is_accepted_in_campaign_rig_and_calibration_files(tmp_path):
    """Editors on Windows start UTF-8 files with a BOM; every TOML file goes through one
    reader (drivers.config.read_config_text), which drops it: the run, its resume (the same
    campaign: the fingerprint is the text without it) and the folder's copies are as without."""
    from calibration.files import read_calibration

    campaign, rig, out = tmp_path / "c.toml", tmp_path / "r.toml", tmp_path / "out"
    campaign.write_text("\ufeff" + CAMPAIGN, encoding="utf-8")
    rig.write_text("\ufeff" + DEMO_RIG, encoding="utf-8")
    assert _quiet(["plan", str(campaign), "--rig", str(rig)])[0] == 0
    run = ["run", str(campaign), "--rig", str(rig), "--out", str(out), "--simulate"]
    assert _quiet(run)[0] == 0
    code, text, _ = _quiet(run)
    assert code == 0 and "(0 steps this run" in text  # resumed: the same campaign
    assert (out / "campaign.toml").read_text(encoding="utf-8") == CAMPAIGN
    white = tmp_path / "white.toml"
    assert _quiet(["calibrate", "radiometric", "white", "--reflectance", "0.99", "--out", str(white)])[0] == 0
    white.write_text("\ufeff" + white.read_text(encoding="utf-8"), encoding="utf-8")
    assert read_calibration(white, "white").body["reflectance"] == 0.99


def test_an_empty_journal_is_started_by_new_run(tmp_path):
    """A zero-byte journal.sqlite (a run stopped before its first write) is an empty journal:
    refused without --new-run (the table above checks the message), started with it."""
    campaign, rig, out = tmp_path / "c.toml", tmp_path / "r.toml", tmp_path / "out"
    campaign.write_text(CAMPAIGN)
    rig.write_text(DEMO_RIG)
    out.mkdir()
    (out / "journal.sqlite").write_bytes(b"")
    run = ["run", str(campaign), "--rig", str(rig), "--out", str(out), "--simulate"]
    assert _quiet(run)[0] == 2 and (out / "journal.sqlite").stat().st_size == 0
    code, text, _ = _quiet(run + ["--new-run"])
    assert code == 0 and "4/4 samples" in text, text
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith("journal.sqlite")) == ["campaign.toml", "rig.toml"]
    assert _quiet(["status", str(out)])[0] == 0


def test_a_table_with_declared_keys_names_a_typo_before_a_missing_key():
    from drivers.config import ConfigError, Table

    with pytest.raises(ConfigError, match=r"^f.toml: design.budget_hours: unknown key in \[design\]; did you mean "
                                          r"budget_h\? \(allowed: budget_h, kind\)$"):
        Table({"budget_hours": 1.0}, "f.toml", "design", keys=("kind", "budget_h")).get("budget_h", float)
    with pytest.raises(AssertionError, match="not among the table's declared keys"):  # a key the parser forgot to declare
        Table({}, "f.toml", "design", keys=("kind",)).get("budget_h", float, 1.0)
