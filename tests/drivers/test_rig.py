import pytest

from drivers.config import ConfigError
from drivers.rig import dump_rig, load_rig, parse_rig

from .rig_examples import GEOMETRY, RIG


def write(tmp_path, text, name="rig.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_example_rig_loads(tmp_path):
    rig = load_rig(write(tmp_path, RIG))
    assert rig.name == "bench-1" and rig.kinematics == "two-arm"
    assert rig.buses["main"].baudrate == 57600
    z = rig.axes["light_zenith"]
    assert (z.id, z.gear_ratio, z.park_deg, z.on_close) == (2, 2.0, 10.0, "park")
    assert rig.axes["detector_azimuth"].min_deg == -170.0  # integers accepted as numbers
    assert rig.detector.driver == "keithley6485" and rig.detector.options["range"] == "auto"
    assert rig.light.options["port"] == "/dev/ttyUSB2"
    assert rig.serial_ports() == {"bus.main": "/dev/ttyUSB0", "detector": "/dev/ttyUSB1", "light": "/dev/ttyUSB2"}


def test_dump_round_trips_and_ports_can_be_replaced(tmp_path):
    rig = load_rig(write(tmp_path, RIG))
    moved = rig.with_ports({"bus.main": "/dev/pts/9", "detector": "/dev/pts/10"})
    again = load_rig(write(tmp_path, dump_rig(moved), "copy.toml"))
    assert again.buses["main"].port == "/dev/pts/9" and again.detector.options["port"] == "/dev/pts/10"
    assert again.axes == rig.axes and again.light == rig.light


@pytest.mark.parametrize(
    "change,key,expect",
    [
        (("max_deg = 85.0\nmax_velocity_deg_s = 30.0", "max_deg = 85.0\nmax_velocity_deg_s = -30.0"),
         "axes.light_zenith.max_velocity_deg_s", "> 0"),
        (("id = 2\n", "id = 1\n"), "axes.light_zenith.id", "already used by axes.light_azimuth"),
        (("id = 2\n", "id = 300\n"), "axes.light_zenith.id", "[0, 252]"),
        (('model = "XM430-W350"\ngear_ratio', 'model = "XM430-W350"\ncolour = "red"\ngear_ratio'), "axes.light_zenith.colour",
         "unknown key in [axes.light_zenith]"),
        (("[axes.detector_zenith]", "[axes.detector_height]"), "axes.detector_height", "unknown axis"),
        (('kinematics = "two-arm"', 'kinematics = "six-axis"'), "rig.kinematics", "expected one of 'two-arm', 'rotating-sample'"),
        (("baudrate = 57600", "baudrate = 12345"), "bus.main.baudrate", "expected one of"),
        (('driver = "keithley6485"', 'driver = "keithley2000"'), "detector.driver", "expected one of 'keithley6485'"),
        (("nplc = 1.0", 'nplc = "fast"'), "detector.nplc", "expected a number, got string 'fast'"),
        (("nplc = 1.0", "nplc = 1.0\nrange = -1"), "detector.range", '"auto" or a current range'),
        (('bus = "main"\nid = 4', 'bus = "aux"\nid = 4'), "axes.detector_zenith.bus", "names no [bus.aux]"),
        (("park_deg = 10.0", "park_deg = 90.0"), "axes.light_zenith.park_deg", "outside the limits"),
        (('[light]\ndriver = "serial-shutter"\nport = "/dev/ttyUSB2"', '[light]\ndriver = "serial-shutter"'), "light.port", "is required"),
        (("[rig]\n", "[rig]\nlocation = 'lab'\n"), "rig.location", "unknown key"),
        (('model = "XL430-W250"', 'model = "XQ999"'), "axes.detector_azimuth.model",
         "'XQ999' is not a servo model the drivers know (known: XM430-W350"),
    ],
)
def test_bad_rig_files_name_file_key_and_expectation(tmp_path, change, key, expect):
    old, new = change
    assert old in RIG
    path = write(tmp_path, RIG.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: {key}: "), msg
    assert expect in msg, msg
    assert "\n" not in msg


def test_missing_joint_unknown_table_malformed_and_missing_file(tmp_path):
    cut = RIG[: RIG.index("[axes.detector_zenith]")] + RIG[RIG.index("[detector]"):]
    with pytest.raises(ConfigError, match=r"kinematics 'two-arm' needs \[axes.detector_zenith\]"):
        load_rig(write(tmp_path, cut))
    with pytest.raises(ConfigError, match=r"rig.toml: camera: unknown key"):
        load_rig(write(tmp_path, RIG + "\n[camera]\ndriver = 'x'\n"))
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_rig(write(tmp_path, RIG + "\n[axes\n"))
    with pytest.raises(ConfigError, match="nothere.toml: file not found"):
        load_rig(tmp_path / "nothere.toml")
    with pytest.raises(ConfigError, match="rig: is required"):
        parse_rig({}, "x.toml")


def test_geometry_collision_and_sample_tables(tmp_path):
    from .rig_examples import GEOMETRY

    rig = load_rig(write(tmp_path, RIG + GEOMETRY))
    g = rig.geometry
    assert (g.light_distance_m, g.max_zenith_deg, g.min_separation_deg) == (0.6, 80.0, 6.0)
    assert g.collisions[0].ranges["delta_azimuth"] == (-30.0, 30.0)
    assert rig.sample == {"model": "Lambert", "albedo": [0.2, 0.5, 0.8], "seed": 3}
    again = load_rig(write(tmp_path, dump_rig(rig), "copy.toml"))
    assert again.geometry == g and again.sample == rig.sample and again.settle_s == rig.settle_s
    bad = GEOMETRY.replace("delta_azimuth = [-30.0, 30.0]", "elbow = [0, 1]")
    with pytest.raises(ConfigError, match=r"geometry.collision\[0\].elbow: is not a joint"):
        load_rig(write(tmp_path, RIG + bad))
    bad = GEOMETRY.replace("max_zenith_deg = 80.0", "max_zenith_deg = 95.0")
    with pytest.raises(ConfigError, match=r"geometry.max_zenith_deg: must lie in \(0, 90\]"):
        load_rig(write(tmp_path, RIG + bad))


def test_collision_rules_are_checked_against_kinematics_and_park(tmp_path):
    from .rig_examples import GEOMETRY

    parks_inside = GEOMETRY.replace("light_zenith = [60.0, 90.0]\ndetector_zenith = [60.0, 90.0]\ndelta_azimuth = [-30.0, 30.0]",
                                    "light_zenith = [0.0, 20.0]")
    with pytest.raises(ConfigError, match="contains the park position"):
        load_rig(write(tmp_path, RIG + parks_inside))
    rotating = (RIG.replace('kinematics = "two-arm"', 'kinematics = "rotating-sample"')
                .replace("[axes.light_azimuth]", "[axes.sample_rotation]"))
    with pytest.raises(ConfigError, match="delta_azimuth needs the two-arm kinematics"):
        load_rig(write(tmp_path, rotating + GEOMETRY))
    with pytest.raises(ConfigError, match=r"detector.integration_s: must be > 0"):
        load_rig(write(tmp_path, RIG.replace('driver = "keithley6485"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\nnplc = 1.0',
                                             'driver = "simulated"\nintegration_s = 0.0')))


def test_an_aperture_as_wide_as_its_distance_is_refused(tmp_path):
    path = write(tmp_path, RIG + GEOMETRY.replace("detector_aperture_m = 0.004", "detector_aperture_m = 0.25"))
    with pytest.raises(ConfigError, match=r"geometry.detector_aperture_m: 0.25 m is not smaller than "
                                          r"detector_distance_m 0.25 m"):
        load_rig(path)


NEWPORT = 'driver = "newport1830c"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\n'


def newport_rig(extra: str = "") -> str:
    block = RIG[RIG.index("[detector]"):RIG.index("[light]")]
    return RIG.replace(block, "[detector]\n" + NEWPORT + extra + "\n")


def test_newport_sample_period_defaults_and_round_trips(tmp_path):
    assert load_rig(write(tmp_path, newport_rig())).detector.options["sample_period_s"] == 0.04
    rig = load_rig(write(tmp_path, newport_rig("sample_period_s = 0.1\n")))
    assert rig.detector.options["sample_period_s"] == 0.1
    again = load_rig(write(tmp_path, dump_rig(rig), "copy.toml"))
    assert again.detector == rig.detector
    assert load_rig(write(tmp_path, newport_rig("sample_period_s = 1\n"))).detector.options["sample_period_s"] == 1.0


@pytest.mark.parametrize("value, expect", [
    ("0", "must lie in (0, 1] s (the meter's sample period, 0.04 s by default); got 0.0"),
    ("-0.04", "must lie in (0, 1] s"),
    ("40", "must lie in (0, 1] s (the meter's sample period, 0.04 s by default); got 40.0"),
    ("1.5", "must lie in (0, 1] s"),
    ("nan", "expected a finite number, got nan"),
    ("inf", "expected a finite number, got inf"),
    ('"fast"', "expected a number, got string 'fast'"),
])
def test_a_bad_newport_sample_period_is_one_line_naming_file_and_key(tmp_path, value, expect):
    path = write(tmp_path, newport_rig(f"sample_period_s = {value}\n"))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: detector.sample_period_s: "), msg
    assert expect in msg and "\n" not in msg, msg


def test_sample_period_is_a_newport_option_only(tmp_path):
    path = write(tmp_path, RIG.replace("nplc = 1.0\n", "nplc = 1.0\nsample_period_s = 0.04\n"))
    with pytest.raises(ConfigError, match=r"detector\.sample_period_s: unknown key"):
        load_rig(path)
