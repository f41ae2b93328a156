"""Dynamixel X-series servos over Protocol 2.0, through the ROBOTIS SDK (``dynamixel_sdk``).

Public API: :class:`DynamixelBus` (an :class:`~drivers.roles.AxisGroup`; its ``axes`` are
:class:`DynamixelAxis`, each an :class:`~drivers.roles.Axis`; its streamed moves for fly scans
return a :class:`StartedMove` and yield :class:`PositionSample`), :func:`ping_all` and
:class:`ServoStatus` for ``gonio status``, :class:`Recovery` records of fault recoveries,
and the control tables in :mod:`.control_table`.

Inside, a module each: :mod:`.link` (the SDK on one port) and :mod:`.retry` (its one retry
policy), :mod:`.sync_read` (Sync Reads falling back on plain Reads), :mod:`.servo` (one
servo's set-up, turn bookkeeping and recovery), :mod:`.units` (joint units <-> register
units), :mod:`.status` (health reports); the bus in layers: :mod:`.core` (state, checks,
stop, abort), :mod:`.motion` (moves and their wait for arrival), :mod:`.streaming` (fly-scan
moves and position streams), :mod:`.bus` (opening via :mod:`.opening`, status, closing).
"""

from .axis import DynamixelAxis
from .bus import DynamixelBus, PositionSample, StartedMove
from .control_table import MODELS, MODELS_BY_NUMBER, ModelTable, decode_hardware_error, model_table
from .servo import Recovery
from .status import ServoStatus, ping_all

__all__ = [
    "DynamixelAxis", "DynamixelBus", "MODELS", "MODELS_BY_NUMBER", "ModelTable", "PositionSample", "Recovery",
    "ServoStatus", "StartedMove",
    "decode_hardware_error", "model_table", "ping_all",
]
