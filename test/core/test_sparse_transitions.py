"""The transition graphs are sparse, ``O(N)`` a level in the model and in the search tables, not ``(K, K)``:
a tree split down to single samples held ``K^2`` values a level (6 GB for 7000 samples, 20 levels)."""

import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, RecognitionConfig
from hdb_collab.core.recognition import (
    PAIRWISE_NODES,
    SPARSE_DP_NODES,
    SearchTables,
    SparseCosts,
    TransitionCosts,
    hierarchical_search,
    solve_dp_arrays,
    solve_dp_sparse,
    transition_weights,
)
from test.conftest import synthetic_demos
from test.core.test_database import small_random_demos
from test.core.test_fast_paths import assert_same_steps, reference_search

DEEP = DatabaseConfig(min_node_size=2, variability_threshold=0.0, max_levels=12, kmeans_restarts=1)


@pytest.fixture(scope="module")
def deep():
    """Two demonstrations (about 300 samples) split until the deepest level's nodes are single samples."""
    return HierarchicalDatabase(DEEP).fit(synthetic_demos(n_demos=2, seed=0))


def stored_bytes(graph):
    """What a CSR array holds: its values, their column indices and its row pointers."""
    return graph.data.nbytes + graph.indices.nbytes + graph.indptr.nbytes


def test_a_deep_tree_stores_the_transitions_seen_alone_not_k_squared(deep):
    n, demos = deep.n_samples, deep.n_demos
    assert deep.levels[-1].size ** 2 > 50 * n  # deep enough that a dense graph dwarfs the samples
    tables = SearchTables(deep, RecognitionConfig())
    for level, costs in zip(deep.levels, tables.weights, strict=True):
        # One count a pair of consecutive samples at most; one probability more a node no pair leaves,
        # which only the demonstrations' last samples are in (one a demonstration at most).
        assert level.transition_counts.nnz <= n - demos
        assert level.transitions.nnz <= n
        for graph in (level.transition_counts, level.transitions):
            assert stored_bytes(graph) <= 16 * n + 8 * (level.size + 1)  # 8-byte values and indices at most
        # The search's costs: a cost a transition, and two bounds and a cost more; its rows are the level's.
        assert costs.seen.shape == (level.transitions.nnz,) and costs.bounds.shape == (2 * level.transitions.nnz,)
        assert costs.seen.nbytes + costs.bounds.nbytes + costs.costs.nbytes <= 40 * n + 8
        assert costs.indptr is level.transitions.indptr and costs.successors is level.transitions.indices


def dense_costs(level, weight):
    """``-lambda log P`` of a level as the dense ``(K, K)`` array the search read before."""
    with np.errstate(divide="ignore"):
        return transition_weights(np.log(level.transitions.toarray()), weight)


@settings(max_examples=25, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_demos=st.integers(1, 4),
    max_levels=st.integers(1, 8),
    weight=st.sampled_from([0.0, 0.5, 1.0, 3.0]),
    jump=st.booleans(),
)
def test_the_costs_among_sets_of_nodes_are_the_dense_ones_bit_for_bit(seed, n_demos, max_levels, weight, jump):
    """Signed zeros included: a transition of probability 1 costs 0 (-0.0 for lambda > 0), one never
    seen ``inf``; with lambda = 0 every transition seen costs a zero and none is taken for a missing one.
    Levels of up to a hundred nodes: sets on either side of ``PAIRWISE_NODES``."""
    config = DatabaseConfig(min_node_size=2, variability_threshold=0.0, max_levels=max_levels, kmeans_restarts=1)
    db = HierarchicalDatabase(config).fit(small_random_demos(seed, n_demos, 2, jump))
    rng = np.random.default_rng(seed)
    for level in db.levels:
        dense, costs = dense_costs(level, weight), TransitionCosts.of(level.transitions, weight)
        assert costs.among(np.arange(level.size)).tobytes() == dense.tobytes()
        nodes = np.flatnonzero(rng.random(level.size) < rng.random())  # as considered: ascending
        assert costs.among(nodes).tobytes() == dense[np.ix_(nodes, nodes)].tobytes()
        certain = level.transitions.toarray() == 1.0  # at the root at least: its one node to itself
        np.testing.assert_array_equal(costs.among(np.arange(level.size))[certain], 0.0)
    assert TransitionCosts.of(db.levels[0].transitions, weight).among(np.array([0])) == 0.0


@pytest.mark.parametrize("weight", [0.0, 1.0])
def test_the_costs_among_nodes_of_a_deep_tree_are_the_dense_ones_on_either_side_of_pairwise_nodes(deep, weight):
    """Pair by pair up to ``PAIRWISE_NODES`` nodes, row by row above: neighbours (as the children of kept
    parents are), spread out, and a whole level of a few hundred nodes."""
    rng = np.random.default_rng(0)
    sizes = (1, PAIRWISE_NODES - 1, PAIRWISE_NODES, PAIRWISE_NODES + 1, 3 * PAIRWISE_NODES)
    rows = 0
    for level in deep.levels:
        dense, costs = dense_costs(level, weight), TransitionCosts.of(level.transitions, weight)
        for n in (n for n in sizes if n <= level.size):
            start = int(rng.integers(0, level.size - n + 1))
            for nodes in (np.arange(start, start + n), np.sort(rng.choice(level.size, n, replace=False))):
                assert costs.among(nodes).tobytes() == dense[np.ix_(nodes, nodes)].tobytes(), (level.size, n)
                rows += n > PAIRWISE_NODES
        assert costs.among(np.arange(level.size)).tobytes() == dense.tobytes()
    assert rows > 0


@pytest.mark.parametrize("solver", ["dp", "exhaustive"])
@pytest.mark.parametrize("start_level", [3, 12])
def test_the_search_of_a_deep_tree_gives_the_reference_answers(deep, solver, start_level):
    """From level 3 down, and on the deepest level alone (all its nodes considered: the costs of a few
    hundred nodes), against the search on dense costs."""
    demo = synthetic_demos(n_demos=3, seed=0)[2]
    rng = np.random.default_rng(start_level)
    windows = 0
    for window in (1, 2, 4):
        if solver == "exhaustive" and deep.levels[min(start_level, deep.depth) - 1].size ** window > 4_000_000:
            continue
        config = RecognitionConfig(window=window, start_level=start_level, solver=solver)
        tables = SearchTables(deep, config)
        for start in range(0, len(demo) - window, 29):
            noisy = demo.human[start : start + window] + rng.normal(scale=0.1, size=(window, 4))
            observed = deep.scaler.transform(noisy)
            try:
                reference = reference_search(deep, observed, config)
            except ValueError:  # too many sequences below the first level for the exhaustive solver
                continue
            assert_same_steps(hierarchical_search(deep, observed, config, tables=tables), reference)
            windows += 1
    assert windows > 10


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 40),
    n=st.integers(1, 6),
    density=st.floats(0.0, 0.6),
    ties=st.booleans(),
)
def test_the_dp_on_the_transitions_seen_is_the_dense_one_bit_for_bit(seed, k, n, density, ties):
    """Sequence, cost and kept nodes: the same additions and exact minima, ties to the lowest source
    (costs and distances drawn from a few values make ties common), unreachable nodes and none."""
    rng = np.random.default_rng(seed)
    dense = np.full((k, k), np.inf)
    seen = rng.random((k, k)) < density
    values = rng.choice([0.0, 0.5, 1.0], size=(k, k)) if ties else rng.random((k, k)) * 3
    dense[seen] = values[seen]
    distances = rng.choice([0.0, 1.0, 2.0], size=(n, k)) if ties else rng.random((n, k)) * 5
    sources, targets = np.nonzero(seen)
    expected = solve_dp_arrays(distances, dense, 1.0)
    found = solve_dp_sparse(distances, SparseCosts.of(sources, targets, dense[seen]), 1.0)
    if expected is None:
        assert found is None
        return
    assert found.cost == expected.cost
    np.testing.assert_array_equal(found.sequence, expected.sequence)
    np.testing.assert_array_equal(found.kept, expected.kept)


def test_a_flat_search_of_a_deep_tree_holds_no_dense_block_of_its_nodes(deep):
    """Every node of the deepest level considered: the DP reads the transitions seen, and the search
    allocates far less than one ``(K, K)`` array of doubles (the dense DP held five at once)."""
    k = deep.levels[-1].size
    assert k > 4 * SPARSE_DP_NODES
    config = RecognitionConfig(window=4, start_level=deep.depth)
    tables = SearchTables(deep, config)
    demo = synthetic_demos(n_demos=3, seed=0)[2]
    window = deep.scaler.transform(demo.human[100:104])
    hierarchical_search(deep, window, config, tables=tables)  # the considered nodes' costs made once
    tracemalloc.start()
    try:
        (step,) = hierarchical_search(deep, window, config, tables=tables)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert step.considered.shape == (k,)
    assert peak < k * k * 8 / 4, (peak, k)
