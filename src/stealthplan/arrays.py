"""The array types of the typed public surface, named once (issue 23)."""

import numpy as np
import numpy.typing as npt

#: float64 arrays: metres, risk, elevations
FloatArray = npt.NDArray[np.float64]
#: boolean masks
BoolArray = npt.NDArray[np.bool_]
#: index arrays (numpy's intp)
IntArray = npt.NDArray[np.intp]
