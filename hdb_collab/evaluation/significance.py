"""Whether one method's per-fold errors are lower than another's beyond the noise of the folds.

A pair of the LASA benchmark has seven folds: a mean over them that is lower by a hair is a coin
toss. The paired sign-flip (permutation) test asks how often the mean difference would be as large
if each fold's difference were as likely to have the other sign; it assumes nothing about the
errors' distribution, and on a handful of folds it is exact.
"""

from __future__ import annotations

import itertools

import numpy as np

SIGNIFICANCE = 0.05  # a difference with a lower p-value is reported as beyond the folds' noise
EXACT_UP_TO = 16  # folds: all 2^n sign vectors are enumerated; more are sampled (fixed seed)
SAMPLES = 1 << 16


def sign_flip_p_value(differences: np.ndarray) -> float:
    """Two-sided p-value of the mean of paired ``differences`` ``(n,)`` being zero."""
    d = np.asarray(differences, dtype=float)
    if d.ndim != 1 or d.shape[0] == 0 or not np.all(np.isfinite(d)):
        raise ValueError(f"paired differences must be a finite, non-empty vector, got shape {d.shape}")
    observed = abs(d.sum())
    if d.shape[0] <= EXACT_UP_TO:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.shape[0])))
        return float(np.mean(np.abs(signs @ d) >= observed * (1 - 1e-12)))
    signs = np.random.default_rng(0).choice((1.0, -1.0), size=(SAMPLES, d.shape[0]))
    return float((1 + np.sum(np.abs(signs @ d) >= observed * (1 - 1e-12))) / (1 + SAMPLES))
