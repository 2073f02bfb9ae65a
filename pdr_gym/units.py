"""Unit conversions at the edges of the package.

pdr-gym is SI inside (m, kg, N, s). The paper states Table 1 and the fuzzy
controller's universe of discourse in centimetres; those are the only places
where centimetres appear, and they are converted here and nowhere else.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Metres per centimetre.
CM: float = 0.01


def cm_to_m(x: ArrayLike) -> NDArray[np.float64]:
    """Convert centimetres to metres."""
    return np.asarray(x, dtype=np.float64) * CM


def m_to_cm(x: ArrayLike) -> NDArray[np.float64]:
    """Convert metres to centimetres."""
    return np.asarray(x, dtype=np.float64) / CM
