"""Voltages as the firmware plays them: the nearest output codes, never above Vmax (for ``learn``'s LUT and
``identify``'s signals alike)."""

from __future__ import annotations

import math

import numpy as np


def quantise(volts, config, v_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest output codes for ``volts`` (kV) on ``config`` (a :class:`~host_ilc.firmware.robotconfig.RobotConfig`:
    its ``kv_per_code`` and ``vmax_code``), never above ``v_max`` kV nor the firmware's Vmax code; and the kV
    they play."""
    top = min(config.vmax_code, math.floor(v_max / config.kv_per_code + 1e-9))
    codes = np.clip(np.round(np.asarray(volts, dtype=float) / config.kv_per_code), 0, top).astype(np.int64)
    return codes, codes * config.kv_per_code


__all__ = ["quantise"]
