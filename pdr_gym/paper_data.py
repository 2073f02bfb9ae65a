"""Data printed in the paper (Pacheco-Escamilla et al., 2022), verbatim, in its units.

Table 1, "Via points and joint space motions", in centimetres. These arrays are
the paper as printed, errata included; :mod:`pdr_gym.params` documents how the
robot's dimensions were fitted to them and which entry is inconsistent.
"""

from __future__ import annotations

import numpy as np

from pdr_gym.units import cm_to_m

#: Table 1, operational space (x, y, z) of the platform centre, cm. Rows: points 0..10.
TABLE1_TASK_CM = np.array(
    [
        [0.0, 0.0, -35.57],
        [0.0, 0.0, -38.97],
        [13.64, 0.0, -38.96],
        [0.0, 13.64, -38.96],
        [-13.64, 0.0, -38.96],
        [0.0, -13.64, -38.96],
        [13.64, 0.0, -67.0],
        [0.0, 13.64, -67.0],
        [-13.64, 0.0, -67.0],
        [0.0, -13.64, -67.0],
        [0.0, 0.0, -35.57],
    ]
)

#: Table 1, joint space (d1, d2, d3) of the carriages, cm. Rows: points 0..10.
TABLE1_JOINT_CM = np.array(
    [
        [0.0, 0.0, 0.0],
        [-3.39, -3.39, -3.39],
        [0.0, -12.06, -12.06],
        [-7.29, -0.87, -16.66],
        [-18.39, -3.39, -3.39],
        [-7.29, -16.66, -0.87],
        [-28.04, -40.11, -40.11],
        [-35.33, -28.91, -44.71],
        [-46.89, -31.43, -31.43],
        [-35.33, -44.71, -28.91],
        [0.0, 0.0, 0.0],
    ]
)

#: The one entry of Table 1 that no geometry reproduces: point 4, joint d1.
#: The printed value is -18.39 cm; the fitted geometry gives -18.85 cm, which is
#: also what the symmetry of the table demands (point 8 minus point 6 in d1 is
#: -46.89 - (-28.04) = -18.85 cm, and the same x-shift at z = -38.96 cm must
#: move d1 by the same amount since point 2 has d1 = 0 exactly).
TABLE1_INCONSISTENT_ENTRY = (4, 0)


def table1_task_points() -> np.ndarray:
    """Table 1's eleven via points in task space, shape (11, 3), metres."""
    return cm_to_m(TABLE1_TASK_CM)


def table1_joint_points() -> np.ndarray:
    """Table 1's joint-space column as printed, shape (11, 3), metres."""
    return cm_to_m(TABLE1_JOINT_CM)
