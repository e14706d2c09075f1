"""A sparse LU of a symmetric positive definite matrix, for :mod:`ccslam.refine`'s solves.

scipy's SuperLU on the matrix scaled to a unit diagonal (``ScaledLU``): the normal
equations of each Levenberg-Marquardt step and the information matrix whose inverse's
columns give the marginal covariances.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ccslam.arrays import FloatArray
from ccslam.errors import RefineError


class ScaledLU:
    """A sparse LU of a symmetric positive definite matrix, scaled to a unit diagonal.

    ``A = D^-1/2 S D^-1/2`` with ``S`` of unit diagonal: the unknowns' scales differ by
    orders (a landmark seen a thousand times, a heading held by a standing robot), and
    the scaling keeps the factorisation's error at that of ``S``'s condition. The order
    ``MMD_AT_PLUS_A`` (minimum degree on the symmetric pattern) gave the least fill on
    these problems (a chain of poses per robot and a dense border of landmarks). The
    matrix is symmetric positive definite, so no pivoting is needed: SuperLU's symmetric
    mode with the diagonal as pivots keeps the minimum-degree order, which on
    small-4robots' joint problem (4109 unknowns) cut the factors' fill from 625k to 151k
    entries and the factorisation from 0.29 s to 0.07 s.
    """

    def __init__(self, a: sp.csc_matrix, what: str) -> None:
        diag = a.diagonal()
        if not np.all(diag > 0.0):
            raise RefineError(f"refine: the {what} has a zero or negative diagonal entry")
        self.d = 1.0 / np.sqrt(diag)
        scale = sp.diags(self.d)
        try:
            self.lu = spla.splu(
                (scale @ a @ scale).tocsc(),
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:  # SuperLU: "Factor is exactly singular"
            raise RefineError(f"refine: the {what} is singular ({exc})") from exc

    def solve(self, b: FloatArray) -> FloatArray:
        d = self.d if b.ndim == 1 else self.d[:, None]
        return np.asarray(d * self.lu.solve(d * b), dtype=np.float64)
