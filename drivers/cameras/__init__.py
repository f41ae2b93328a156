"""Camera drivers behind the :class:`~drivers.roles.Camera` role.

- :class:`OpenCVCamera` (``drivers.cameras.opencv``): ``cv2.VideoCapture`` devices, averaged
  linear-scaled frames.
- :class:`GPhoto2Camera` (``drivers.cameras.gphoto2``): raw files from a DSLR through the
  ``gphoto2`` tool.
- :class:`RawFolderCamera` (``drivers.cameras.raw_folder``): raw files from a folder written
  by the camera's own tethering software.
- ``drivers.cameras.raw_files``: what both raw cameras share (:data:`RAW_EXTENSIONS`,
  :func:`is_raw_file`, atomic transfer, their base class).

The rig file's ``raw-tether`` detector is either raw camera (its ``mode``).

Importing this package does not import ``cv2`` (or ``rawpy``, which no driver uses): the
OpenCV driver is loaded on first use, by :func:`open_camera` or by touching
``drivers.cameras.OpenCVCamera``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ..roles import Camera
from .gphoto2 import GPhoto2Camera
from .raw_files import RAW_EXTENSIONS, is_raw_file
from .raw_folder import RawFolderCamera

if TYPE_CHECKING:
    from .opencv import OpenCVCamera

__all__ = ["CAMERA_KINDS", "GPhoto2Camera", "OpenCVCamera", "RAW_EXTENSIONS", "RawFolderCamera",
           "is_raw_file", "open_camera"]

CAMERA_KINDS = {
    "opencv": ("drivers.cameras.opencv", "OpenCVCamera"),
    "gphoto2": ("drivers.cameras.gphoto2", "GPhoto2Camera"),
    "raw_folder": ("drivers.cameras.raw_folder", "RawFolderCamera"),
}
"""``open_camera`` kinds → (module, class)."""


def open_camera(kind: str, **kwargs: Any) -> Camera:
    """Open a camera driver by kind, importing its library only now.

    Parameters
    ----------
    kind : {"opencv", "gphoto2", "raw_folder"}
        Which driver.
    **kwargs
        The driver's constructor arguments.

    Raises
    ------
    ValueError
        Unknown ``kind``.
    """
    try:
        module_name, class_name = CAMERA_KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown camera kind {kind!r}; expected one of {sorted(CAMERA_KINDS)}") from None
    cls = getattr(importlib.import_module(module_name), class_name)
    return cls(**kwargs)


def __getattr__(name: str) -> Any:
    # PEP 562: ``from drivers.cameras import OpenCVCamera`` works, but cv2 loads only then.
    if name == "OpenCVCamera":
        from .opencv import OpenCVCamera

        return OpenCVCamera
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
