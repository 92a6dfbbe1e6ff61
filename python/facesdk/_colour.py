"""sRGB and linear light (IEC 61966-2-1), shared by the renderer, the texture step and
the sample subject."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["linear_to_srgb", "srgb8", "srgb_to_linear"]


def srgb_to_linear(c: NDArray[Any] | Sequence[float]) -> NDArray[np.float32]:
    """sRGB values in [0, 1] to linear light."""
    c = np.asarray(c, dtype=np.float32)
    out: NDArray[np.float32] = np.where(
        c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4
    ).astype(np.float32)
    return out


def linear_to_srgb(c: NDArray[Any] | Sequence[float]) -> NDArray[np.float32]:
    """Linear light in [0, 1] to sRGB values."""
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    out: NDArray[np.float32] = np.where(
        c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1 / 2.4) - 0.055
    ).astype(np.float32)
    return out


def srgb8(linear: Sequence[float]) -> list[int]:
    """A linear colour as sRGB bytes."""
    return [int(v) for v in np.round(linear_to_srgb(linear) * 255)]
