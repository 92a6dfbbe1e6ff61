"""Native core of facesdk (Rust, via PyO3). Use the public API in ``facesdk`` instead."""

import numpy as np
from numpy.typing import NDArray

__version__: str

class RigInputError(Exception):
    """Raised by the native rig for an invalid mesh."""

def control_normals(
    vertices: NDArray[np.float32], faces: NDArray[np.uint32]
) -> NDArray[np.float32]:
    """Unit normal at every node of a control mesh (paper §2.3, step 1)."""
