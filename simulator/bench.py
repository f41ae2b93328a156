"""A rig's simulated twin: the world and the simulated devices, with the rig's kinematics,
limits, speeds and geometry. Used for rigs whose devices say ``driver = "simulated"`` and
for ``--simulate`` dry runs of real rigs (their drivers are replaced, nothing else)."""

from __future__ import annotations

from dataclasses import fields

from drivers.rig import CAMERA_DRIVERS, RigConfig

from .clock import VirtualClock
from .devices import LampModel, SimulatedAxisGroup, SimulatedLight, SimulatedPhotocell, World
from .photocell import PhotocellModel
from .sample import sample_from_table

#: Name prefix of the temporary folder a simulated camera writes its raw files into: scratch,
#: removed once copied or decoded (:meth:`acquisition.run.bench.Bench.discard_scratch`).
SCRATCH_PREFIX = "gonio-camera-"


def _options(cls, options, rename=None):
    rename = rename or {}
    known = {f.name for f in fields(cls)}
    out = {}
    for key, value in (options or {}).items():
        key = rename.get(key, key)
        if key in known and value is not None:
            out[key] = value
    return out


def photocell_model(rig: RigConfig) -> PhotocellModel:
    det = rig.detector
    if det is None or det.driver != "simulated":
        return PhotocellModel()
    opts = _options(PhotocellModel, det.options)
    rng = det.options.get("range", "auto")
    return PhotocellModel(**opts, range_a=None if rng == "auto" else float(rng))


def lamp_model(rig: RigConfig) -> LampModel:
    light = rig.light
    return (LampModel(**_options(LampModel, light.options)) if light is not None and light.driver == "simulated"
            else LampModel())


def simulated_world(rig: RigConfig, clock: VirtualClock | None = None) -> World:
    sample = sample_from_table(rig.sample, rig.path)
    return World(rig.kinematics, rig.axes, rig.geometry, sample, clock or VirtualClock(), lamp_model(rig), rig.settle_s,
                 rig.changer)


class _WorldModel:
    """The world's current sample as a model (a white reference swaps it in and out)."""

    def __init__(self, world: World):
        self.world = world

    @property
    def current(self):
        return self.world.sample.model

    @property
    def channels(self):
        return getattr(self.current, "channels", None)

    def eval(self, wi, wo):
        return self.current.eval(wi, wo)


def simulated_camera(world: World, rig: RigConfig, folder):
    """A camera on the detector arm, looking at the sample centre, lit by the world's lamp."""
    from drivers.kinematics import detector_arm_azimuth_deg, detector_camera, directions

    from .camera import SimulatedCamera
    from .render import CameraPose, Intrinsics, PointLight

    o = rig.detector.options if rig.detector is not None else {}
    g = world.geometry

    visit = {"key": None}

    def pose_source():
        key = (world.moves, world.light_on, world.sample.seed)
        if key != visit["key"]:  # a new visit of a configuration: repeats count from 0 again
            visit["key"] = key
            camera.new_visit()
        phi_i, theta_i, phi_o, theta_o = world.configuration_deg()
        # the camera rides the detector arm: its roll follows the arm's azimuth joint (turned
        # with the sample on a rotating-sample rig, upside down through the pole)
        arm = detector_arm_azimuth_deg(world.kinematics, world.physical_joints_deg())
        pose = CameraPose(*detector_camera(phi_o, theta_o, g.detector_distance_m, arm))
        if not world.light_on:
            return pose, None
        intensity = world.lamp.intensity(world.clock.now(), world.light_on_since_s)
        return pose, PointLight(directions(phi_i, theta_i) * g.light_distance_m, intensity)

    camera = SimulatedCamera(_WorldModel(world), pose_source, world.clock,
                             intrinsics=Intrinsics.centred(o.get("width", 320), o.get("height", 240),
                                                           o.get("focal_px", 1200.0)),
                             folder=folder, output="dng", seed=world.sample.seed, name="simulated",
                             sample_size_m=o.get("sample_size_m", 0.05), readout_s=o.get("readout_s", 0.05))
    return camera


def simulated_devices(rig: RigConfig, clock: VirtualClock | None = None, capture_folder=None):
    """(world, axes, detector, light) for the rig, all simulated. A camera detector writes
    its raw files into ``capture_folder`` (a temporary folder by default)."""
    world = simulated_world(rig, clock)
    light = rig.light
    switchable = light is None or light.driver != "always-on"
    if light is not None and light.driver == "simulated":
        switchable = bool(light.options.get("switchable", True))
    if rig.detector is not None and rig.detector.driver in CAMERA_DRIVERS:
        import tempfile

        detector = simulated_camera(world, rig, capture_folder or tempfile.mkdtemp(prefix=SCRATCH_PREFIX))
    else:
        detector = SimulatedPhotocell(world, photocell_model(rig))
    return (world, SimulatedAxisGroup(world), detector, SimulatedLight(world, switchable=switchable))
