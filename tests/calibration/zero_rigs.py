"""The zero-offset tests' rigs: the demo rig (light and detector arms) and a rotating-sample rig."""

from importlib.resources import files

DEMO_RIG = files("acquisition") / "defaults" / "demo_rig.toml"

ROTATING = """
[rig]
name = "turntable"
kinematics = "rotating-sample"
[bus.main]
driver = "simulated"
[axes.sample_rotation]
bus = "main"
id = 1
model = "XM430-W350"
min_deg = -180.0
max_deg = 180.0
max_velocity_deg_s = 60.0
max_acceleration_deg_s2 = 120.0
[axes.light_zenith]
bus = "main"
id = 2
model = "XM430-W350"
min_deg = -85.0
max_deg = 85.0
max_velocity_deg_s = 45.0
max_acceleration_deg_s2 = 90.0
zero_offset_deg = 1.0
[axes.detector_azimuth]
bus = "main"
id = 3
model = "XM430-W350"
min_deg = -180.0
max_deg = 180.0
max_velocity_deg_s = 60.0
max_acceleration_deg_s2 = 120.0
[axes.detector_zenith]
bus = "main"
id = 4
model = "XM430-W350"
min_deg = -85.0
max_deg = 85.0
max_velocity_deg_s = 45.0
max_acceleration_deg_s2 = 90.0
[detector]
driver = "simulated"
[light]
driver = "simulated"
"""
