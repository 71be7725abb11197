"""The paired sign-flip test, and the per-pair tables' counts of pairs lower beyond the folds' noise."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.evaluation import EvaluationConfig, Results, report
from hdb_collab.evaluation.significance import EXACT_UP_TO, sign_flip_p_value


def exact(differences) -> float:
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=len(differences))))
    return float(np.mean(np.abs(signs @ differences) >= abs(np.sum(differences)) * (1 - 1e-12)))


def test_seven_folds_all_one_way_give_the_smallest_p_value_of_seven_folds():
    assert sign_flip_p_value(np.arange(1.0, 8.0)) == pytest.approx(2 / 128)
    assert sign_flip_p_value(-np.arange(1.0, 8.0)) == pytest.approx(2 / 128)


def test_no_difference_or_a_balanced_one_is_no_evidence():
    assert sign_flip_p_value(np.zeros(7)) == 1.0
    assert sign_flip_p_value(np.array([1.0, -1.0, 2.0, -2.0])) == 1.0


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-10, 10, allow_nan=False), min_size=1, max_size=10))
def test_the_p_value_is_a_probability_that_ignores_the_order_and_the_sign_of_all(values):
    d = np.array(values)
    p = sign_flip_p_value(d)
    assert 0 < p <= 1
    assert p == pytest.approx(sign_flip_p_value(-d[::-1]))


def test_beyond_the_exact_size_the_sampled_p_value_is_the_exact_one_within_sampling_error():
    d = np.random.default_rng(3).normal(0.4, 1.0, EXACT_UP_TO + 2)
    assert sign_flip_p_value(d) == pytest.approx(exact(d), abs=0.01)
    assert sign_flip_p_value(d) == sign_flip_p_value(d)  # a fixed seed: the same table every time


@pytest.mark.parametrize("bad", [np.array([]), np.array([1.0, np.nan]), np.ones((2, 2))])
def test_unusable_differences_are_refused(bad):
    with pytest.raises(ValueError, match="paired differences"):
        sign_flip_p_value(bad)


def test_the_per_pair_table_counts_pairs_lower_and_those_beyond_noise():
    pairs = ("A:B", "C:D", "E:F")
    config = EvaluationConfig(pairs=pairs, conditions=(10,), methods=("x", "y"))
    runs = []
    # A:B: x lower on every fold (p = 2/128); C:D: x lower on the mean only; E:F: y lower everywhere.
    x_below_y = {"A:B": [1.0] * 7, "C:D": [3.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0], "E:F": [-1.0] * 7}
    for pair, gaps in x_below_y.items():
        for fold, gap in enumerate(gaps):
            runs.append({"pair": pair, "fold": fold, "condition": 10, "method": "y", "mse": 5.0, "seconds": 0.0})
            runs.append({"pair": pair, "fold": fold, "condition": 10, "method": "x", "mse": 5.0 - gap, "seconds": 0.0})
    table = report.markdown_per_pair(Results(config, runs), "x", "y").splitlines()
    assert table[2] == "| A:B | **4.0** / 5.0 |"
    assert table[3] == "| C:D | **4.9** / 5.0 |"
    assert table[-3] == "| pairs lower | 2 / 1 |"
    assert table[-2] == "| of them p < 0.05 | 1 / 1 |"
    pooled = np.concatenate([-np.array(g) for g in x_below_y.values()])
    assert table[-1] == f"| all folds, p | {sign_flip_p_value(pooled):.2g} |"
