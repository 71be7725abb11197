"""The dynamic-programming solver must agree exactly with the exhaustive reference."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, RecognitionConfig
from hdb_collab.core.recognition import (
    Recogniser,
    SearchConfigError,
    check_search,
    hierarchical_search,
    solve_dp,
    solve_exhaustive,
    transition_weights,
)
from test.conftest import synthetic_demos


def random_problem(seed: int, k: int, n: int, sparsity: float, weight: float, ties: bool = False):
    """Distances and transition costs of one level; with ``ties`` both are drawn from a few values (whole
    distances, whole transition counts), so that several sequences share the best cost."""
    rng = np.random.default_rng(seed)
    if ties:
        distances = rng.integers(0, 3, size=(n, k)).astype(float)
        p = rng.integers(1, 3, size=(k, k)) * (rng.random((k, k)) > sparsity) + 0.0
    else:
        distances = rng.gamma(2.0, 1.0, size=(n, k))
        p = rng.random((k, k)) * (rng.random((k, k)) > sparsity)
    np.fill_diagonal(p, np.maximum(np.diag(p), rng.random(k) * (rng.random(k) > sparsity / 2)))
    rows = p.sum(axis=1, keepdims=True)
    p = np.where(rows > 0, p / np.where(rows > 0, rows, 1), 0.0)
    with np.errstate(divide="ignore"):
        weights = transition_weights(np.log(p), weight)
    return distances, weights


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 6),
    n=st.integers(1, 6),
    sparsity=st.sampled_from([0.0, 0.3, 0.6]),
    weight=st.sampled_from([0.0, 0.5, 1.0, 3.0]),
    cut_off=st.sampled_from([0.0, 0.5, 2.0, 10.0]),
    ties=st.booleans(),
)
def test_dp_and_exhaustive_agree(seed, k, n, sparsity, weight, cut_off, ties):
    """Also where several sequences are best: both take the one whose last node is lowest, then the one before."""
    distances, weights = random_problem(seed, k, n, sparsity, weight, ties)
    dp = solve_dp(distances, weights, cut_off)
    ex = solve_exhaustive(distances, weights, cut_off)
    if ex is None:
        assert dp is None
        return
    assert dp is not None
    np.testing.assert_array_equal(dp.sequence, ex.sequence)
    assert dp.cost == ex.cost
    np.testing.assert_array_equal(dp.kept, ex.kept)
    # The best sequence's cost is what its terms add up to.
    s = ex.sequence
    total = distances[np.arange(n), s].sum() + sum(weights[s[i], s[i + 1]] for i in range(n - 1))
    assert np.isclose(total, ex.cost)


def test_kept_nodes_are_exactly_those_in_a_sequence_within_the_cut_off():
    distances, weights = random_problem(7, 4, 3, 0.2, 1.0)
    solution = solve_dp(distances, weights, 1.5)
    kept = set()
    for seq in itertools.product(range(4), repeat=3):
        cost = distances[np.arange(3), seq].sum() + weights[seq[0], seq[1]] + weights[seq[1], seq[2]]
        if cost <= solution.cost + 1.5:
            kept |= set(seq)
    assert set(np.flatnonzero(solution.kept)) == kept


def test_infeasible_windows_give_no_solution():
    distances = np.ones((3, 2))
    weights = np.full((2, 2), np.inf)
    assert solve_dp(distances, weights, 1.0) is None
    assert solve_exhaustive(distances, weights, 1.0) is None


def test_exhaustive_refuses_an_explosion():
    with pytest.raises(ValueError, match="exceeds max_sequences"):
        solve_exhaustive(np.ones((8, 10)), np.zeros((10, 10)), 1.0, max_sequences=1000)


def test_an_exhaustive_search_the_first_level_cannot_run_is_refused_before_any_window(database):
    """The first level searched considers all its nodes in every window: K^window sequences."""
    first = min(3, database.depth)
    k = database.levels[first - 1].size
    window = next(n for n in range(1, 64) if k**n > 4_000_000)
    config = RecognitionConfig(window=window, solver="exhaustive")
    message = rf"solver exhaustive with window {window} .* level searched, {first}, has {k} nodes, so {k}\^{window}"
    with pytest.raises(SearchConfigError, match=message):
        Recogniser(database, config)
    with pytest.raises(SearchConfigError, match=message):
        check_search([level.size for level in database.levels], config)
    check_search([level.size for level in database.levels], RecognitionConfig(window=window - 1, solver="exhaustive"))
    Recogniser(database, RecognitionConfig(window=window))  # dp runs any window


def test_an_exhaustive_search_too_large_below_the_first_level_names_the_level(database):
    """``check_search`` bounds the first level only; deeper, the cut-off may keep more nodes than it
    can enumerate, and the error did not say where."""
    config = RecognitionConfig(window=4, start_level=1, cut_off=1e9, solver="exhaustive", max_sequences=4**4)
    window = database.scaler.transform(database.human[:4])
    level = next(k for k, lv in enumerate(database.levels) if lv.size**4 > 4**4) + 1
    with pytest.raises(ValueError, match=rf"level {level} of {database.depth}, \d+ nodes considered: exhaustive"):
        hierarchical_search(database, window, config)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 1000),
    window=st.integers(1, 6),
    cut_off=st.sampled_from([0.0, 0.3, 1.0, 3.0]),
    weight=st.sampled_from([0.0, 1.0, 2.0]),
    start_level=st.integers(1, 4),
)
def test_hierarchical_search_is_solver_independent(seed, window, cut_off, weight, start_level):
    demos = synthetic_demos(n_demos=3, seed=seed % 5)
    db = _database(seed % 5)
    rng = np.random.default_rng(seed)
    demo = demos[rng.integers(len(demos))]
    start = rng.integers(0, len(demo) - window)
    observed = db.scaler.transform(demo.human[start : start + window] + rng.normal(scale=0.2, size=(window, 4)))
    steps = {
        solver: hierarchical_search(
            db,
            observed,
            RecognitionConfig(
                window=window, cut_off=cut_off, transition_weight=weight, solver=solver, start_level=start_level
            ),
        )
        for solver in ("dp", "exhaustive")
    }
    assert len(steps["dp"]) == len(steps["exhaustive"]) > 0
    for a, b in zip(steps["dp"], steps["exhaustive"], strict=True):
        assert a.level == b.level
        np.testing.assert_array_equal(a.sequence, b.sequence)
        assert a.cost == b.cost
        np.testing.assert_array_equal(a.kept, b.kept)


_DATABASES: dict[int, HierarchicalDatabase] = {}


def _database(seed: int) -> HierarchicalDatabase:
    if seed not in _DATABASES:
        _DATABASES[seed] = HierarchicalDatabase(DatabaseConfig(min_node_size=30, max_levels=5)).fit(
            synthetic_demos(n_demos=3, seed=seed)
        )
    return _DATABASES[seed]


def test_the_refusal_of_an_astronomical_exhaustive_search_can_be_printed():
    """Python refuses to print an integer of more than 4300 digits: 4^10000 is given as a power of ten."""
    config = RecognitionConfig(window=10_000, start_level=1, solver="exhaustive")
    with pytest.raises(SearchConfigError, match=r"4\^10000 = about 10\^6021 sequences"):
        check_search([4], config)
    with pytest.raises(SearchConfigError, match=r"4\^12 = 16777216 sequences"):
        check_search([4], RecognitionConfig(window=12, start_level=1, solver="exhaustive"))
