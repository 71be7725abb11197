"""The paired sign-flip test, and the per-pair tables' counts of pairs lower beyond the folds' noise."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.evaluation import EvaluationConfig, Results, report
from hdb_collab.evaluation.significance import EXACT_UP_TO, chance_lower_on, sign_flip_p_value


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


def test_an_equal_method_is_lower_on_at_least_8_of_10_pairs_56_times_in_1024():
    pairs = [np.random.default_rng(k).normal(0.0, 1.0, 7) for k in range(10)]
    assert chance_lower_on(pairs, [0.0] * 10, 8) == pytest.approx(56 / 1024)
    assert chance_lower_on(pairs, [0.0] * 10, 0) == pytest.approx(1.0)


def test_the_chance_on_one_pair_counts_the_sign_patterns_below_the_margin():
    # Deviations from the mean 1 are 0, -2, 2: the sign patterns' means are 4/3, 0, 0, -4/3 (two each);
    # shifted by -0.5, three of the four are below zero.
    assert chance_lower_on([np.array([1.0, -1.0, 3.0])], [0.5], 1) == pytest.approx(0.75)
    # No margin: the two zero means are ties, each half a chance.
    assert chance_lower_on([np.array([1.0, -1.0, 3.0])], [0.0], 1) == pytest.approx(0.5)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.lists(st.floats(-10, 10, allow_nan=False), min_size=2, max_size=7), min_size=1, max_size=5),
    st.floats(0, 5),
    st.floats(0, 5),
)
def test_a_larger_margin_never_lowers_the_chance_and_a_huge_one_makes_it_certain(pairs, small, extra):
    pairs = [np.array(p) for p in pairs]
    n = len(pairs)
    for at_least in range(n + 1):
        low = chance_lower_on(pairs, [small] * n, at_least)
        high = chance_lower_on(pairs, [small + extra] * n, at_least)
        assert 0 <= low <= high + 1e-12 <= 1 + 1e-12
    assert chance_lower_on(pairs, [100.0] * n, n) == pytest.approx(1.0)
    assert chance_lower_on(pairs, [-100.0] * n, 1) == pytest.approx(0.0)


def test_margins_must_match_the_pairs_and_the_count_be_possible():
    with pytest.raises(ValueError, match="one margin per pair"):
        chance_lower_on([np.ones(3)], [0.1, 0.2], 1)
    with pytest.raises(ValueError, match="at_least within 0..1"):
        chance_lower_on([np.ones(3)], [0.1], 2)


def test_the_pairs_target_table_gives_the_chance_per_margin_and_the_measured_count():
    config = EvaluationConfig(pairs=("A:B", "C:D"), conditions=(5, 10), methods=("x", "y"))
    runs = []
    for pair, gap in (("A:B", 1.0), ("C:D", -1.0)):  # x lower than y on A:B only
        for condition in (5, 10):
            for fold, noise in enumerate((0.5, -0.5, 0.2)):
                run = {"pair": pair, "fold": fold, "condition": condition, "seconds": 0.0}
                runs += [{**run, "method": "y", "mse": 10.0}, {**run, "method": "x", "mse": 10.0 - gap + noise}]
    table = report.markdown_pairs_target(Results(config, runs), "x", "y", 2).splitlines()
    assert table[0] == "| x better than y on every pair by | 5 % | 10 % |"
    assert len(table) == 2 + len(report.TARGET_MARGINS) + 1
    assert table[2].startswith("| 0% of y's MSE: chance of >= 2 of 2 pairs lower | ")
    assert table[-2] == "| 20% of y's MSE: chance of >= 2 of 2 pairs lower | 1.00 | 1.00 |"  # 2 > any fold's deviation
    assert table[-1] == "| measured: pairs lower | 1 | 1 |"
    differences = [np.array([-1.0 + n for n in (0.5, -0.5, 0.2)]), np.array([1.0 + n for n in (0.5, -0.5, 0.2)])]
    assert table[3].split(" | ")[1] == f"{chance_lower_on(differences, [0.2, 0.2], 2):.2f}"
