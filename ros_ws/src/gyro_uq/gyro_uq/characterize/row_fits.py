"""Least squares of many devices on one design, each device's numbers independent of the others in the array.

A population characterised in instance ranges (one range per Dask task) must give every device the same
numbers as a run of the whole population, to the last bit. ``np.linalg.lstsq(design, outputs.T)`` with
several right-hand sides and BLAS products over the device axis do not: OpenBLAS picks its kernels and its
summation order by the number of columns, so a device's coefficients change in the last bits with the
devices beside it (measured: 199 of 200 column blocks differ between 1-, 2-, 3-, 8- and 100-column calls).
Here the design's pseudo-inverse (the same matrix for every device) is applied row by row with an
elementwise product and a sum along each row, which numpy reduces per row (pairwise summation of that row
alone), so a device's result depends only on its own row.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["least_squares_rows"]


def least_squares_rows(design: NDArray[np.float64], outputs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least-squares coefficients of each row of ``outputs`` on ``design``.

    Parameters
    ----------
    design : ndarray, shape (M, K)
        Regressors at the M points (full column rank).
    outputs : ndarray, shape (D, M)
        One row per device [any unit].

    Returns
    -------
    ndarray, shape (D, K)
        Coefficients minimising ‖design·c − row‖² per row [unit of outputs per unit of design].
    """
    design = np.asarray(design, dtype=np.float64)
    # C order: each row contiguous, so the sum below is numpy's pairwise sum of that row alone. (A boolean
    # mask on the sample axis, rate[:, keep], returns Fortran order, where the sum runs down the columns.)
    rows = np.ascontiguousarray(outputs, dtype=np.float64)
    if design.ndim != 2 or rows.ndim != 2 or rows.shape[1] != design.shape[0]:
        raise ValueError(f"design {design.shape} and outputs {rows.shape}; need (M, K) and (D, M)")
    pseudo_inverse = np.linalg.pinv(design)  # (K, M), from the design alone
    return np.stack(
        [np.sum(np.multiply(rows, weights[None, :], order="C"), axis=1) for weights in pseudo_inverse], axis=1
    )
