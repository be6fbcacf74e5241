"""Robust statistics shared by the estimators (plain Python + numpy, no ROS)."""
from statistics import median

import numpy as np

MAD_TO_SIGMA = 1.4826    # 1 / Φ⁻¹(3/4): a Gaussian's median absolute deviation → its sigma


def robust_sigma(x, centre, axis=None):
    """MAD_TO_SIGMA × the median absolute deviation of ``x`` from ``centre`` (units of
    ``x``): the standard deviation of a Gaussian, barely moved by outliers.

    Parameters
    ----------
    x : a numpy array (reduced along ``axis``, None = all of it), or a sequence of
        numbers (plain Python: a few dozen values cost a tenth of numpy's call).
    centre : the centre the deviations are taken from (a median), broadcast against x.
    axis : numpy arrays only.
    """
    if isinstance(x, np.ndarray):
        return MAD_TO_SIGMA * np.median(np.abs(x - centre), axis=axis)
    return MAD_TO_SIGMA * median(abs(v - centre) for v in x)
