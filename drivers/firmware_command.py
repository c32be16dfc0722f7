"""The check of one cycle's firmware command, shared by every firmware channel.

:func:`check_command` validates the arguments of
:meth:`drivers.firmware_api.FirmwareChannel.set_command` (the mode and the five targets).
It runs once per drive and bus cycle, so :mod:`drivers.compiled` compiles it;
:mod:`drivers.firmware` re-exports it.
"""

from __future__ import annotations

import math
from typing import Final

from drivers.errors import FirmwareError
from drivers.firmware_api import FirmwareMode

#: Bound once (the compiled module looks a name up per call).
_isfinite: Final = math.isfinite
#: The integer values of :class:`~drivers.firmware_api.FirmwareMode`.
VALID_MODES: Final = frozenset(int(m) for m in FirmwareMode)
#: The names of the targets, in the order of ``set_command``.
TARGET_NAMES = ("position_target", "velocity_target", "torque_target_Nm", "velocity_offset",
                "torque_offset_Nm")  # fmt: skip


def check_command(
    mode: FirmwareMode | int,
    position_target: float,
    velocity_target: float,
    torque_target_Nm: float,
    velocity_offset: float,
    torque_offset_Nm: float,
) -> int:
    """Validate one cycle's command (the arguments of
    :meth:`drivers.firmware_api.FirmwareChannel.set_command`).

    Returns
    -------
    int
        The mode as its integer value.

    Raises
    ------
    drivers.errors.FirmwareError
        If the mode is not a :class:`~drivers.firmware_api.FirmwareMode` or a target is not
        finite (the message names it; a finite overflow of their sum is accepted).
    """
    if isinstance(mode, bool) or not isinstance(mode, int):
        raise FirmwareError(f"mode = {mode!r} is not a FirmwareMode (0, 8, 9, 10)")
    value = int(mode)  # an IntEnum member's value (cheaper than hashing the member itself)
    if value not in VALID_MODES:
        raise FirmwareError(f"mode = {mode!r} is not a FirmwareMode (0, 8, 9, 10)")
    # one isfinite on the sum catches any NaN/inf (a NaN or inf term makes the sum
    # non-finite); only then look for the culprit
    total = position_target + velocity_target + torque_target_Nm + velocity_offset
    if not _isfinite(total + torque_offset_Nm):
        values = (position_target, velocity_target, torque_target_Nm, velocity_offset,
                  torque_offset_Nm)  # fmt: skip
        for name, target in zip(TARGET_NAMES, values, strict=True):
            if not math.isfinite(target):
                raise FirmwareError(f"{name} = {target!r} must be finite")
    return value


__all__ = ["TARGET_NAMES", "VALID_MODES", "check_command"]
