"""Compatibility names: the raw cameras now live in :mod:`drivers.cameras.raw_folder`
(:class:`RawFolderCamera`), :mod:`drivers.cameras.gphoto2` (:class:`GPhoto2Camera`) and
:mod:`drivers.cameras.raw_files` (what they share). Import from those; this module only
re-exports them for code that still imports ``drivers.cameras.raw_tether``.
"""

from .gphoto2 import ConfigEntry, GPhoto2Camera, parse_get_config, parse_shutter_speed
from .raw_files import RAW_EXTENSIONS, is_raw_file, transfer_atomically
from .raw_folder import RawFolderCamera

__all__ = ["RAW_EXTENSIONS", "ConfigEntry", "GPhoto2Camera", "RawFolderCamera", "is_raw_file",
           "parse_get_config", "parse_shutter_speed", "transfer_atomically"]
