"""The optimised recognition gives exactly the answers of the straightforward code it replaced,
and the optimised DMP fit and forcing term the same values up to rounding.

``reference_solve_dp`` and ``reference_search`` are the solver and the search as they were before
the fast paths (per-level distances, ``np.ix_`` sub-matrices of dense ``(K, K)`` transition costs,
a parent mask, argmin-indexed costs); they are kept here only to pin the fast code to them, bit for
bit. ``solve_dp_arrays`` is the numpy DP the one on Python floats (``solve_dp_lists``) replaced for
small levels; it still solves the large ones, and both are pinned to the reference and to each other.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, Recogniser, RecognitionConfig
from hdb_collab.core import dmp as dmp_module
from hdb_collab.core.dmp import DMP, DMPConfig, _banded_basis, _derivative, basis
from hdb_collab.core.recognition import (
    SMALL_DP_NODES,
    LevelSolution,
    SearchTables,
    _distances,
    _threshold,
    hierarchical_search,
    solve_dp,
    solve_dp_arrays,
    solve_dp_lists,
    solve_exhaustive,
    transition_weights,
)
from test.conftest import synthetic_demos
from test.core.test_solvers import random_problem


def reference_solve_dp(distances, weights, cut_off):
    n, k = distances.shape
    alpha = np.empty((n, k))
    back = np.empty((n, k), dtype=np.int64)
    alpha[0] = distances[0]
    columns = np.arange(k)
    for i in range(1, n):
        candidates = alpha[i - 1][:, None] + weights
        back[i] = np.argmin(candidates, axis=0)
        alpha[i] = candidates[back[i], columns] + distances[i]
    last = int(np.argmin(alpha[-1]))
    best = float(alpha[-1, last])
    if not np.isfinite(best):
        return None
    sequence = np.empty(n, dtype=np.int64)
    sequence[-1] = last
    for i in range(n - 1, 0, -1):
        sequence[i - 1] = back[i, sequence[i]]
    beta = np.zeros((n, k))
    for i in range(n - 2, -1, -1):
        beta[i] = np.min(weights + (distances[i + 1] + beta[i + 1])[None, :], axis=1)
    through = (alpha + beta).min(axis=0)
    return LevelSolution(sequence=sequence, cost=best, kept=through <= _threshold(best, cut_off))


def reference_search(db, window, config):
    """Returns ``(level, considered, sequence, cost, kept)`` per level searched."""
    with np.errstate(divide="ignore"):
        log_p = [np.log(level.transitions.toarray()) for level in db.levels]
    weights = [transition_weights(log, config.transition_weight) for log in log_p]
    if config.solver == "dp":
        solver = reference_solve_dp
    else:

        def solver(d, w, c):
            return solve_exhaustive(d, w, c, config.max_sequences)

    level = min(config.start_level, db.depth) - 1
    considered = np.arange(db.levels[level].size)
    steps = []
    while True:
        difference = window[:, None, :] - db.levels[level].human_mean_std[considered][None, :, :]
        distances = np.sqrt(np.einsum("nkd,nkd->nk", difference, difference))
        solution = solver(distances, weights[level][np.ix_(considered, considered)], config.cut_off)
        if solution is None:
            break
        steps.append((level + 1, considered, considered[solution.sequence], solution.cost, considered[solution.kept]))
        if level == db.depth - 1:
            break
        considered = np.flatnonzero(np.isin(db.levels[level + 1].parent, considered[solution.kept]))
        level += 1
    return steps


def assert_same_steps(fast, reference):
    assert len(fast) == len(reference)
    for step, (level, considered, sequence, cost, kept) in zip(fast, reference, strict=True):
        assert step.level == level
        np.testing.assert_array_equal(step.considered, considered)
        np.testing.assert_array_equal(step.sequence, sequence)
        assert step.cost == cost  # bit for bit, not approximately
        np.testing.assert_array_equal(step.kept, kept)
        assert (step.considered.dtype, step.sequence.dtype, step.kept.dtype) == (considered.dtype,) * 3


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 40),
    n=st.integers(1, 16),
    sparsity=st.sampled_from([0.0, 0.3, 0.6, 0.9]),
    weight=st.sampled_from([0.0, 0.5, 1.0, 3.0]),
    cut_off=st.sampled_from([0.0, 0.5, 2.0, 10.0]),
)
def test_fast_dp_equals_the_reference_dp(seed, k, n, sparsity, weight, cut_off):
    distances, weights = random_problem(seed, k, n, sparsity, weight)
    fast, reference = solve_dp(distances, weights, cut_off), reference_solve_dp(distances, weights, cut_off)
    if reference is None:
        assert fast is None
        return
    np.testing.assert_array_equal(fast.sequence, reference.sequence)
    assert fast.sequence.dtype == reference.sequence.dtype
    assert fast.cost == reference.cost
    np.testing.assert_array_equal(fast.kept, reference.kept)


def _on_lists(distances, weights, cut_off):
    return solve_dp_lists(distances.tolist(), weights.ravel().tolist(), weights.T.ravel().tolist(), cut_off)


@settings(max_examples=600, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.one_of(st.sampled_from([2, 4]), st.integers(1, SMALL_DP_NODES), st.integers(SMALL_DP_NODES + 1, 40)),
    n=st.one_of(st.integers(1, 6), st.integers(7, 16)),
    sparsity=st.sampled_from([0.0, 0.3, 0.6, 0.9, 1.0]),
    weight=st.sampled_from([0.0, 0.5, 1.0, 3.0]),
    cut_off=st.sampled_from([0.0, 0.5, 2.0, 10.0]),
    ties=st.booleans(),
)
def test_the_dp_on_python_floats_equals_the_dp_on_arrays(seed, k, n, sparsity, weight, cut_off, ties):
    """Both paths called directly, whichever side of ``SMALL_DP_NODES`` K is (2 and 4 often: they have
    code of their own): the same sequence, the same cost bit for bit, the same kept nodes, as the
    reference and, up to six positions (as ``test_solvers``), the exhaustive solver. ``ties`` makes
    several sequences equally good, sparsity 0.9-1.0 forbids most transitions (zero probability),
    weight 0 is lambda = 0 (every allowed transition costs 0.0 or -0.0). Beyond six positions, with
    ties, the reference DP itself can break a tie otherwise than the exhaustive solver (seed 5813,
    K = 4, n = 7, weight 0.5: two prefixes one ulp apart at position 2 end on the same total)."""
    distances, weights = random_problem(seed, k, n, sparsity, weight, ties)
    found = _on_lists(distances, weights, cut_off)
    arrays, reference = solve_dp_arrays(distances, weights, cut_off), reference_solve_dp(distances, weights, cut_off)
    exhaustive = solve_exhaustive(distances, weights, cut_off) if n <= 6 and k**n <= 50_000 else reference
    if reference is None:
        assert found is None and arrays is None and exhaustive is None
        return
    sequence, cost, kept = found
    if n == 1:  # one position reads no transition costs
        assert solve_dp_lists(distances.tolist(), [], [], cut_off) == found
    for other in (reference, arrays, exhaustive):
        assert sequence == other.sequence.tolist()
        assert cost == other.cost and type(cost) is float
        assert kept == other.kept.tolist()


@pytest.mark.parametrize("k", range(1, SMALL_DP_NODES + 3))
@pytest.mark.parametrize("n", [1, 2, 4])
def test_the_dp_on_python_floats_with_every_transition_forbidden(k, n):
    """No allowed sequence beyond one position: ``None`` from both paths; one position needs none."""
    distances = np.random.default_rng(k).gamma(2.0, 1.0, size=(n, k))
    weights = np.full((k, k), np.inf)
    found, arrays = _on_lists(distances, weights, 2.0), solve_dp_arrays(distances, weights, 2.0)
    if n > 1:
        assert found is None and arrays is None
    else:
        assert found == (arrays.sequence.tolist(), arrays.cost, arrays.kept.tolist())


def test_solve_dp_runs_small_levels_on_python_floats_and_large_ones_on_arrays(monkeypatch):
    import hdb_collab.core.recognition as recognition

    calls = []
    monkeypatch.setattr(recognition, "solve_dp_arrays", lambda *args: calls.append(args[0].shape[1]))
    for k in (1, SMALL_DP_NODES, SMALL_DP_NODES + 1):
        distances, weights = random_problem(k, k, 4, 0.3, 1.0)
        solve_dp(distances, weights, 2.0)
    assert calls == [SMALL_DP_NODES + 1]


def test_fast_dp_equals_exhaustive_on_a_large_flat_level():
    """K = 30 nodes, window 4: 810 000 sequences enumerated, the DP's answer the same."""
    for seed in range(5):
        distances, weights = random_problem(seed, 30, 4, 0.5, 1.0)
        dp, ex = solve_dp(distances, weights, 2.0), solve_exhaustive(distances, weights, 2.0)
        np.testing.assert_array_equal(dp.sequence, ex.sequence)
        assert dp.cost == ex.cost
        np.testing.assert_array_equal(dp.kept, ex.kept)


_DATABASES: dict[int, HierarchicalDatabase] = {}


def _database(seed: int) -> HierarchicalDatabase:
    if seed not in _DATABASES:
        _DATABASES[seed] = HierarchicalDatabase(DatabaseConfig(min_node_size=20, max_levels=6)).fit(
            synthetic_demos(n_demos=4, seed=seed)
        )
    return _DATABASES[seed]


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 1000),
    window=st.integers(1, 16),
    cut_off=st.sampled_from([0.0, 0.3, 1.0, 3.0]),
    weight=st.sampled_from([0.0, 1.0, 2.0]),
    start_level=st.integers(1, 7),
    solver=st.sampled_from(["dp", "exhaustive"]),
    max_stacked=st.sampled_from([0, 4096]),
    max_cached=st.sampled_from([1, 1024]),
)
def test_fast_search_equals_the_reference_search(
    seed, window, cut_off, weight, start_level, solver, max_stacked, max_cached
):
    """Levels of at most ``SMALL_DP_NODES`` considered nodes on Python floats, larger ones on arrays;
    the second search of the same window reads the considered nodes kept by the first."""
    if solver == "exhaustive":
        window = min(window, 4)
    db = _database(seed % 4)
    rng = np.random.default_rng(seed)
    demo = synthetic_demos(n_demos=4, seed=seed % 4)[rng.integers(4)]
    start = rng.integers(0, len(demo) - window)
    observed = db.scaler.transform(demo.human[start : start + window] + rng.normal(scale=0.2, size=(window, 4)))
    config = RecognitionConfig(
        window=window, cut_off=cut_off, transition_weight=weight, solver=solver, start_level=start_level
    )
    tables = SearchTables(db, config, max_stacked=max_stacked, max_cached=max_cached)
    reference = reference_search(db, observed, config)
    assert_same_steps(hierarchical_search(db, observed, config, tables=tables), reference)
    assert_same_steps(hierarchical_search(db, observed, config, tables=tables), reference)
    assert_same_steps(hierarchical_search(db, observed, config), reference)


@pytest.mark.parametrize("solver", ["dp", "exhaustive"])
def test_a_window_of_one_position_searches_large_levels_on_python_floats_with_the_reference_answers(solver):
    """One position has no transitions: every level on Python floats, the large ones too."""
    large = 0
    for seed in range(40):
        db = _database(seed % 4)
        rng = np.random.default_rng(seed)
        demo = synthetic_demos(n_demos=4, seed=seed % 4)[rng.integers(4)]
        observed = db.scaler.transform(demo.human[rng.integers(len(demo))][None] + rng.normal(scale=0.2, size=(1, 4)))
        config = RecognitionConfig(window=1, cut_off=float(rng.choice([0.0, 1.0, 3.0])), solver=solver)
        steps = hierarchical_search(db, observed, config)
        assert_same_steps(steps, reference_search(db, observed, config))
        large += any(len(step.considered) > SMALL_DP_NODES for step in steps)
    assert large > 0


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    window=st.integers(1, 16),
    scale=st.sampled_from([1e-300, 1e-8, 1.0, 1e8, 1e150]),
    start_level=st.integers(1, 7),
)
def test_the_stacked_distances_are_the_broadcast_ones_bit_for_bit(seed, window, scale, start_level):
    db = _database(seed % 4)
    tables = SearchTables(db, RecognitionConfig(window=window, start_level=start_level))
    observed = np.random.default_rng(seed).normal(scale=scale, size=(window, db.human.shape[1]))
    np.testing.assert_array_equal(tables.stacked_distances(observed), _distances(observed, tables.stacked))


def test_recogniser_streams_the_reference_answers():
    """A whole left-out demonstration streamed through a Recogniser, window 4 and 16; with room for
    two sets of considered nodes, the tables forget them again and again."""
    demos = synthetic_demos(n_demos=5, seed=3)
    db = HierarchicalDatabase(DatabaseConfig(min_node_size=15, max_levels=7)).fit(demos[:4])
    for window, max_cached in ((4, 1024), (16, 1024), (4, 2)):
        config = RecognitionConfig(window=window)
        recogniser = Recogniser(db, config)
        recogniser._tables = SearchTables(db, config, max_cached=max_cached)
        for state in demos[4].human:
            recogniser.observe(state)
            assert_same_steps(recogniser.recognise().steps, reference_search(db, recogniser.window, config))


def reference_forcing(dmp, s):
    """The banded forcing term as it was: the weights gathered per band, summed with einsum."""
    values, columns, reach = _banded_basis(dmp.config, s)
    padded = np.pad(dmp.weights, ((reach, reach), (0, 0)))
    return np.einsum("bn,bnd->nd", values, padded[columns])


def reference_weights(config, positions, period):
    """DMP weights as they were: the ridge solution operator ``(n_basis, M)`` applied to the target."""
    y = np.asarray(positions, dtype=float)
    tau = (y.shape[0] - 1) * period
    dy = np.gradient(y, period, axis=0)
    ddy = np.gradient(dy, period, axis=0)
    target = tau**2 * ddy - config.alpha_z * (config.beta_z * (y[-1] - y) - tau * dy)
    phi = basis(config, np.linspace(0.0, 1.0, y.shape[0]))
    operator = np.linalg.solve(phi.T @ phi + config.ridge * np.eye(config.n_basis), phi.T)
    return operator @ target


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), samples=st.integers(3, 1500), n_basis=st.sampled_from([1, 5, 30, 60]))
def test_dmp_fit_and_forcing_equal_the_reference_to_rounding(seed, samples, n_basis):
    """Not bit for bit (BLAS sums in another order, the weights are solved for directly): to 1e-9."""
    rng = np.random.default_rng(seed)
    config = DMPConfig(n_basis=n_basis)
    positions = np.cumsum(rng.normal(size=(samples, 3)), axis=0)
    dmp = DMP.fit(positions, 0.01, config)
    expected = reference_weights(config, positions, 0.01)
    np.testing.assert_allclose(dmp.weights, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    s = np.sort(rng.random(2 * samples))
    expected = reference_forcing(dmp, s)
    np.testing.assert_allclose(dmp.forcing(s), expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), samples=st.integers(3, 1500), period=st.floats(1e-4, 1.0))
def test_the_dmp_derivative_is_numpys_gradient_bit_for_bit(seed, samples, period):
    positions = np.cumsum(np.random.default_rng(seed).normal(size=(samples, 3)), axis=0)
    once = _derivative(positions, period)
    np.testing.assert_array_equal(once, np.gradient(positions, period, axis=0))
    np.testing.assert_array_equal(_derivative(once, period), np.gradient(once, period, axis=0))


def test_a_whole_movement_rollout_uses_the_fits_basis_and_gives_the_general_rollouts_answer(monkeypatch):
    """The rollout over the fitting grid reads the cached basis; a rollout that is not over it computes it."""
    rng = np.random.default_rng(5)
    positions = np.cumsum(rng.normal(size=(400, 2)), axis=0)
    dmp = DMP.fit(positions, 0.01)
    start = positions[0] + 1.0
    evaluated = []
    monkeypatch.setattr(dmp_module, "basis", lambda *args: evaluated.append(args) or basis(*args))
    cached = dmp.rollout(start, 0.01)
    assert evaluated == []  # the fit's grid, from the cache
    # The same movement rolled out from a start time a hair above 0 takes the general path.
    general = dmp.rollout(start, 0.01, start_time=1e-300)
    for name in ("positions", "velocities", "accelerations"):
        np.testing.assert_allclose(getattr(cached, name), getattr(general, name), rtol=1e-12, atol=1e-9)
