"""Whether one method's per-fold errors are lower than another's beyond the noise of the folds.

A pair of the LASA benchmark has seven folds: a mean over them that is lower by a hair is a coin
toss. The paired sign-flip (permutation) test asks how often the mean difference would be as large
if each fold's difference were as likely to have the other sign; it assumes nothing about the
errors' distribution, and on a handful of folds it is exact. The same sign flips say what a target
"lower on at least k of the pairs" asks for: how likely a method that is better by a given margin
on every pair, with folds as noisy as the measured ones, is to meet it.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

SIGNIFICANCE = 0.05  # a difference with a lower p-value is reported as beyond the folds' noise
EXACT_UP_TO = 16  # folds: all 2^n sign vectors are enumerated; more are sampled (fixed seed)
SAMPLES = 1 << 16


def sign_flip_p_value(differences: np.ndarray) -> float:
    """Two-sided p-value of the mean of paired ``differences`` ``(n,)`` being zero."""
    d = _checked(differences)
    observed = abs(d.sum())
    signs, exact = _signs(d.shape[0])
    extreme = np.sum(np.abs(signs @ d) >= observed * (1 - 1e-12))
    return float(extreme / signs.shape[0] if exact else (1 + extreme) / (1 + signs.shape[0]))


def chance_lower_on(pair_differences: Sequence[np.ndarray], margins: Sequence[float], at_least: int) -> float:
    """The chance of being lower on at least ``at_least`` pairs for a method better by ``margins`` on each.

    ``pair_differences`` holds one vector of paired fold differences per pair (first minus second,
    as measured), ``margins`` one margin per pair. On each pair the hypothetical method's fold
    differences are the measured ones' deviations from their mean, each as likely to have either
    sign, shifted to the mean ``-margin``: as noisy as measured, better by the margin. Pairs are
    independent (the count's chance is the Poisson-binomial of the pairs'); a tie counts half.
    """
    if len(margins) != len(pair_differences) or not 0 <= at_least <= len(pair_differences):
        raise ValueError(
            f"need one margin per pair and at_least within 0..{len(pair_differences)}, "
            f"got {len(margins)} margins for {len(pair_differences)} pairs and at_least {at_least}"
        )
    count = np.array([1.0])  # the distribution of how many pairs are lower
    for differences, margin in zip(pair_differences, margins, strict=True):
        d = _checked(differences)
        signs, _ = _signs(d.shape[0])
        means = signs @ np.abs(d - d.mean()) / d.shape[0] - margin
        lower = float(np.mean(means < -1e-12) + 0.5 * np.mean(np.abs(means) <= 1e-12))
        count = np.convolve(count, (1.0 - lower, lower))
    return float(count[at_least:].sum())


def _checked(differences: np.ndarray) -> np.ndarray:
    d = np.asarray(differences, dtype=float)
    if d.ndim != 1 or d.shape[0] == 0 or not np.all(np.isfinite(d)):
        raise ValueError(f"paired differences must be a finite, non-empty vector, got shape {d.shape}")
    return d


@lru_cache(maxsize=32)
def _signs(n: int) -> tuple[np.ndarray, bool]:
    """Sign vectors ``(S, n)``: all of them up to ``EXACT_UP_TO`` folds (True), else a fixed-seed sample.

    Made once per fold count (read-only): a table tests every pair and condition with the same ones.
    """
    if n <= EXACT_UP_TO:
        signs, exact = np.array(list(itertools.product((1.0, -1.0), repeat=n))), True
    else:
        signs, exact = np.random.default_rng(0).choice((1.0, -1.0), size=(SAMPLES, n)), False
    signs.setflags(write=False)
    return signs, exact
