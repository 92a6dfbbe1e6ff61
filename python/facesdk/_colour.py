"""sRGB and linear light (IEC 61966-2-1) for the package: the conversions of the native
renderer (``facesdk-render``'s ``colour`` module), so the texture step, the sample
subject and the renders all round the same way."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._arrays import require

#: Rec. 709 luminance of linear RGB.
LUMA = np.array([0.2126, 0.7152, 0.0722])

__all__ = ["linear_to_srgb8", "srgb8", "srgb8_to_linear"]


def srgb8_to_linear(values: NDArray[np.uint8]) -> NDArray[np.float32]:
    """sRGB bytes (any shape) as linear light in [0, 1], float32 of the same shape."""
    out: NDArray[np.float32] = _core.srgb8_to_linear(require(values, np.uint8))
    return out


def linear_to_srgb8(values: NDArray[Any] | Sequence[float]) -> NDArray[np.uint8]:
    """Linear light (any shape; clamped to [0, 1]) as sRGB bytes of the same shape."""
    out: NDArray[np.uint8] = _core.linear_to_srgb8(require(values, np.float32))
    return out


def srgb8(linear: Sequence[float]) -> list[int]:
    """A linear colour as sRGB bytes."""
    return [int(v) for v in linear_to_srgb8(np.asarray(linear, np.float32))]
