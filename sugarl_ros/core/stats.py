"""The statistics every result reports (pure; rliable is imported when first used): the interquartile mean
with a stratified-bootstrap 95% CI, and how a table cell shows it."""
from __future__ import annotations

import numpy as np

BOOTSTRAP_REPS = 2000


def iqm_ci(scores, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, list[float]]:
    """The interquartile mean of `scores` and its stratified-bootstrap 95% CI (rliable, as the paper reports).

    `scores` is a list of per-episode values (one task) or a (runs, tasks) matrix: rliable resamples runs
    within each task. A fixed `seed` makes a report repeat exactly."""
    from rliable import library as rly
    from rliable import metrics as rly_metrics

    matrix = np.asarray(scores, float)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    np.random.seed(seed)   # rliable draws its bootstrap samples from numpy's global RNG
    point, ci = rly.get_interval_estimates({"x": matrix}, lambda x: np.array([rly_metrics.aggregate_iqm(x)]), reps=reps)
    return float(point["x"][0]), [float(ci["x"][0, 0]), float(ci["x"][1, 0])]


def iqm(values) -> float:
    """The interquartile mean of a set of values (rliable's: the mean of the middle 50%)."""
    from rliable import metrics as rly_metrics

    return float(rly_metrics.aggregate_iqm(np.asarray(values, float)))


def cell(point: float, ci, digits: int = 2) -> str:
    """A table cell of a point estimate and its CI: 'IQM [low, high]'."""
    return f"{point:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
