"""Robust statistics shared by the estimators (plain Python + numpy, no ROS)."""
from collections.abc import Iterable
from statistics import median
from typing import Any

import numpy as np

MAD_TO_SIGMA = 1.4826    # 1 / Φ⁻¹(3/4): a Gaussian's median absolute deviation → its sigma


def robust_sigma(x: np.ndarray | Iterable[float], centre: Any,
                 axis: int | None = None) -> Any:
    """Return MAD_TO_SIGMA × the median absolute deviation of ``x`` from ``centre``.

    In the units of ``x``: the standard deviation of a Gaussian, barely moved by outliers.

    Parameters
    ----------
    x : ndarray or iterable of float
        A numpy array (reduced along ``axis``, None = all of it), or numbers (plain
        Python: cheaper than numpy's call for a few dozen values).
    centre : float or ndarray
        The centre the deviations are taken from (a median), broadcast against x.
    axis : int or None
        numpy arrays only.

    Returns
    -------
    float or ndarray
        The robust sigma (an array for an array reduced along ``axis``).
    """
    if isinstance(x, np.ndarray):
        return MAD_TO_SIGMA * np.median(np.abs(x - centre), axis=axis)
    return MAD_TO_SIGMA * median(abs(v - centre) for v in x)
