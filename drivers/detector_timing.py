"""A rig's detector timing by driver name, without opening the device.

:func:`detector_timing` finds the :class:`~drivers.roles.DetectorTiming` of a rig file's
``[detector]`` (a :class:`~drivers.rig.DeviceConfig`): a real driver's class describes its own
(``Keithley6485.timing(options)``, ``Newport1830C.timing``, ``RawCamera.timing``), imported
only when asked, and none of those modules loads numpy or a camera library. Two kinds are
described here instead: the OpenCV camera, whose module loads ``cv2`` as it is imported, and
the simulated detectors, which the rig file configures but which live in ``simulator/`` (which
drivers may not import): their ``readout_s`` option, with the simulator's default.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Callable, Mapping

from .roles import DetectorTiming

if TYPE_CHECKING:
    from .rig import DeviceConfig

#: Detector drivers whose class describes its timing (``cls.timing(options)``): module, class.
TIMED_CLASSES: dict[str, tuple[str, str]] = {
    "keithley6485": ("drivers.keithley6485", "Keithley6485"),
    "newport1830c": ("drivers.newport1830c", "Newport1830C"),
    "raw-tether": ("drivers.cameras.raw_files", "RawCamera"),
}
#: The OpenCV camera's readout and transfer of a frame [s] (drivers.cameras.opencv loads cv2).
OPENCV_READOUT_S = 0.05
#: The simulated photocell's readout [s] when the rig gives none (simulator.photocell's default).
SIMULATED_READOUT_S = 0.005
#: The simulated camera's readout [s] when the rig gives none (simulator.camera's default).
SIMULATED_CAMERA_READOUT_S = 0.05


def _readout_option(options: Mapping[str, Any], default: float) -> float:
    """A simulated detector's ``readout_s`` option (None or absent: ``default``); 0 is a readout too."""
    value = options.get("readout_s")
    return float(default if value is None else value)


def _simulated_photocell(options: Mapping[str, Any]) -> DetectorTiming:
    # it streams: each reading its integration and readout, back to back on the world's clock
    return DetectorTiming(readout_s=_readout_option(options, SIMULATED_READOUT_S), streams_buffered=True,
                          back_to_back=True)


def _simulated_camera(options: Mapping[str, Any]) -> DetectorTiming:
    # its frames, too, follow each other on the world's clock: exposure + readout each
    return DetectorTiming(readout_s=_readout_option(options, SIMULATED_CAMERA_READOUT_S), camera=True,
                          back_to_back=True)


def _opencv(options: Mapping[str, Any]) -> DetectorTiming:
    return DetectorTiming(readout_s=OPENCV_READOUT_S, camera=True)


#: Detector drivers described here (see the module notes): driver -> timing of its options.
TIMED_HERE: dict[str, Callable[[Mapping[str, Any]], DetectorTiming]] = {
    "opencv": _opencv,
    "simulated": _simulated_photocell,
    "simulated-camera": _simulated_camera,
}


def detector_timing(dev: DeviceConfig | None) -> DetectorTiming:
    """The timing of a rig's detector ``dev`` (None, no detector: nothing to read out, no
    streaming, the exposure integrated). Opens no device and loads no heavy library.

    Raises
    ------
    ValueError
        ``dev.driver`` is not a detector driver (naming the known ones).
    """
    if dev is None:
        return DetectorTiming()
    here = TIMED_HERE.get(dev.driver)
    if here is not None:
        return here(dev.options)
    found = TIMED_CLASSES.get(dev.driver)
    if found is None:
        known = ", ".join(sorted([*TIMED_CLASSES, *TIMED_HERE]))
        raise ValueError(f"detector driver {dev.driver!r} has no timing: expected one of {known}")
    cls = getattr(importlib.import_module(found[0]), found[1])
    timing: DetectorTiming = cls.timing(dev.options)
    return timing
