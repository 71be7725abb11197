from collections import Counter

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hdb_collab.core import DatabaseConfig, Demonstration, HierarchicalDatabase, Recogniser, RecognitionConfig
from hdb_collab.core.database import NotFittedError, Scaler, _variability
from hdb_collab.core.tracking import HDBTrackMethod
from test.conftest import assert_same_levels


def members(level, node):
    return np.flatnonzero(level.labels == node)


def assert_stores_the_transitions_seen(level, pairs):
    """The level's sparse graphs are the brute-force ``pairs`` counts ``(K, K)``: the counts hold the pairs
    seen alone, the probabilities those and an absorbing node's 1 to itself; rows sum to 1."""
    absorbing = pairs.sum(axis=1) == 0
    allowed = (pairs > 0) | np.diag(absorbing)
    np.testing.assert_array_equal(level.transition_counts.toarray(), pairs)
    assert level.transition_counts.nnz == np.count_nonzero(pairs)
    assert level.transitions.nnz == np.count_nonzero(allowed)
    np.testing.assert_array_equal(level.transitions.toarray() > 0, allowed)
    np.testing.assert_array_equal(np.diag(level.transitions.toarray())[absorbing], 1.0)
    np.testing.assert_allclose(level.transitions.sum(axis=1), 1.0)


def test_every_level_partitions_all_samples(database):
    n = database.n_samples
    for level in database.levels:
        assert level.labels.shape == (n,)
        assert set(np.unique(level.labels)) == set(range(level.size))
        assert level.count.sum() == n


def test_levels_nest_and_leaves_are_copied_down(database):
    levels = database.levels
    assert database.depth > 3
    for upper, lower in zip(levels[:-1], levels[1:], strict=True):
        np.testing.assert_array_equal(lower.parent[lower.labels], upper.labels)
        for node in range(upper.size):
            children = np.flatnonzero(lower.parent == node)
            if upper.is_leaf[node]:
                assert children.size == 1
                np.testing.assert_array_equal(members(lower, children[0]), members(upper, node))
                assert lower.is_leaf[children[0]]
            else:
                assert children.size == 2
    assert levels[-1].is_leaf.all()


def test_stop_criterion_is_respected(database, demos):
    cfg = database.config
    z = database.scaler.transform(database.human)
    root = _variability(z)
    for number, level in enumerate(database.levels, start=1):
        for node in range(level.size):
            idx = members(level, node)
            stops = (
                idx.size < cfg.min_node_size
                or _variability(z[idx]) < cfg.variability_threshold * root
                or number == cfg.max_levels
            )
            if not level.is_leaf[node]:
                assert not stops


def spread(z):
    """RMS distance of standardised samples ``(n, d)`` to their mean (DESIGN.md 2, "variability")."""
    return float(np.sqrt(np.mean(np.sum((z - z.mean(axis=0)) ** 2, axis=1))))


def test_every_leaf_above_the_last_level_meets_the_stop_criterion(database):
    """A node stops splitting below max_levels only when it is too small or varies too little."""
    cfg = database.config
    z = database.scaler.transform(database.human)
    root = spread(z)
    early = 0
    for number, level in enumerate(database.levels[: cfg.max_levels - 1], start=1):
        for node in np.flatnonzero(level.is_leaf):
            idx = members(level, node)
            assert idx.size < cfg.min_node_size or spread(z[idx]) < cfg.variability_threshold * root, (number, node)
            early += 1
    assert early > 0  # the fixture's tree has such leaves (level 5 of 6)


def small_random_demos(seed, n_demos, dims, jump=False):
    """A few short random walks, some states held for a few samples (a node is left and entered again);
    with ``jump`` each ends with a leap far away (a node that only the demonstrations' ends reach)."""
    rng = np.random.default_rng(seed)
    demos = []
    for i in range(n_demos):
        steps = rng.normal(size=(int(rng.integers(2, 25)), dims))
        human = np.repeat(np.cumsum(steps, axis=0), rng.integers(1, 4, size=steps.shape[0]), axis=0)
        if jump:
            human = np.vstack([human, human[-1] + 30.0 * rng.normal(size=dims)])
        robot = np.cumsum(rng.normal(size=(human.shape[0], 1)), axis=0)
        axes = ("x", "y", "z")[:dims]
        demos.append(Demonstration.from_positions(f"d{i}", human, robot, 0.01, axes, ("j",)))
    return demos


@settings(max_examples=25, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_demos=st.integers(1, 5),
    dims=st.integers(1, 3),
    min_node_size=st.integers(2, 8),
    max_levels=st.integers(1, 6),
    variability_threshold=st.sampled_from([0.0, 0.05, 0.2]),
    jump=st.booleans(),
)
def test_the_tree_of_small_random_demonstrations_keeps_its_invariants(
    seed, n_demos, dims, min_node_size, max_levels, variability_threshold, jump
):
    """Every level partitions all samples and nests under the one above; n_v, m_v, the transition counts
    (pairs within one demonstration), the start and end counts are what the labels say; rows sum to 1."""
    demos = small_random_demos(seed, n_demos, dims, jump)
    config = DatabaseConfig(min_node_size, variability_threshold, max_levels, kmeans_restarts=1)
    db = HierarchicalDatabase(config).fit(demos)
    n = sum(len(d) for d in demos)
    z = db.scaler.transform(db.human)
    root = spread(z)
    assert db.n_samples == n and 1 <= db.depth <= max_levels
    assert db.levels[0].size == 1 and db.levels[-1].is_leaf.all()
    for number, level in enumerate(db.levels, start=1):
        k = level.size
        assert level.labels.shape == (n,) and set(level.labels.tolist()) == set(range(k))
        assert level.count.sum() == n
        np.testing.assert_array_equal(level.count, [np.sum(level.labels == v) for v in range(k)])
        passes, pairs = np.zeros(k, dtype=int), np.zeros((k, k), dtype=int)
        starts, ends = np.zeros(k, dtype=int), np.zeros(k, dtype=int)
        for demo, start in zip(demos, db.offsets[:-1], strict=True):
            seq = level.labels[start : start + len(demo)].tolist()
            starts[seq[0]] += 1
            ends[seq[-1]] += 1
            for i, node in enumerate(seq):
                passes[node] += i == 0 or seq[i - 1] != node  # a maximal run of this demo in the node
                if i + 1 < len(seq):
                    pairs[node, seq[i + 1]] += 1
        np.testing.assert_array_equal(level.passes, passes)
        assert_stores_the_transitions_seen(level, pairs)
        assert level.transition_counts.sum() == n - len(demos)  # no pair across two demonstrations
        np.testing.assert_array_equal(level.start_count, starts)
        np.testing.assert_array_equal(level.end_count, ends)
        for node in range(k):
            idx = members(level, node)
            stops = idx.size < min_node_size or spread(z[idx]) < variability_threshold * root
            if not level.is_leaf[node]:
                assert not stops and number < max_levels
            elif number < max_levels:
                assert stops or (z[idx] == z[idx][0]).all(), (number, node)  # or it cannot be split in two
    for upper, lower in zip(db.levels[:-1], db.levels[1:], strict=True):
        np.testing.assert_array_equal(lower.parent[lower.labels], upper.labels)
        assert np.all(np.diff(lower.parent) >= 0)  # nodes in the order of their parents
        children = np.bincount(lower.parent, minlength=upper.size)
        np.testing.assert_array_equal(children, np.where(upper.is_leaf, 1, 2))


@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rows=st.integers(2, 60),
    columns=st.integers(1, 5),
    magnitude=st.integers(-4, 4),
)
def test_the_scaler_gives_the_fitted_samples_zero_mean_and_unit_std(seed, rows, columns, magnitude):
    rng = np.random.default_rng(seed)
    scale = 10.0**magnitude
    states = scale * (
        rng.normal(size=columns) * 5 + rng.uniform(0.1, 3.0, size=columns) * rng.normal(size=(rows, columns))
    )
    assume(np.all(states.std(axis=0) > 1e-6 * scale))  # not a (nearly) still column: a case of its own below
    z = Scaler.fit(states).transform(states)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(z.std(axis=0), 1.0, rtol=1e-9)


def test_the_fixture_database_standardises_its_human_states_and_keeps_a_constant_column_in_raw_units(database):
    z = database.scaler.transform(database.human)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z.std(axis=0), 1.0, rtol=1e-12)
    states = np.column_stack([database.human, np.full(database.n_samples, 0.3)])
    scaler = Scaler.fit(states)
    assert scaler.scale[-1] == 1.0 and scaler.mean[-1] == pytest.approx(0.3, rel=1e-12)
    np.testing.assert_array_equal(scaler.transform(states)[:, -1], states[:, -1] - scaler.mean[-1])
    live = states[:3].copy()
    live[:, -1] += 1e-6  # a micron off the constant height is a micron off in standardised units
    np.testing.assert_allclose(scaler.transform(live)[:, -1], 1e-6, rtol=1e-6)
    np.testing.assert_allclose(scaler.transform(live)[:, :-1], z[:3], atol=1e-12)


def test_node_means_are_the_means_of_their_members(database):
    z = database.scaler.transform(database.human)
    for level in database.levels:
        for node in range(level.size):
            idx = members(level, node)
            np.testing.assert_allclose(level.human_mean[node], database.human[idx].mean(axis=0), atol=1e-12)
            np.testing.assert_allclose(level.human_mean_std[node], z[idx].mean(axis=0), atol=1e-12)
            np.testing.assert_allclose(level.robot_mean[node], database.robot[idx].mean(axis=0), atol=1e-12)


def test_counts_passes_and_transitions_match_a_brute_force_count(database):
    offsets = database.offsets
    for level in database.levels:
        counts, passes, starts, ends = Counter(), Counter(), Counter(), Counter()
        pairs = np.zeros((level.size, level.size), dtype=int)
        for d in range(database.n_demos):
            seq = level.labels[offsets[d] : offsets[d + 1]].tolist()
            starts[seq[0]] += 1
            ends[seq[-1]] += 1
            for i, node in enumerate(seq):
                counts[node] += 1
                if i == 0 or seq[i - 1] != node:
                    passes[node] += 1
                if i + 1 < len(seq):
                    pairs[node, seq[i + 1]] += 1
        for node in range(level.size):
            assert level.count[node] == counts[node]
            assert level.passes[node] == passes[node]
            assert level.start_count[node] == starts[node]
            assert level.end_count[node] == ends[node]
        assert_stores_the_transitions_seen(level, pairs)
        seen = pairs.sum(axis=1) > 0
        transitions = level.transitions.toarray()
        np.testing.assert_allclose(transitions[seen], pairs[seen] / pairs[seen].sum(axis=1, keepdims=True))


def test_building_twice_gives_identical_models(demos):
    config = DatabaseConfig(min_node_size=10, max_levels=6, seed=3)
    assert_same_levels(HierarchicalDatabase(config).fit(demos), HierarchicalDatabase(config).fit(demos))


def test_max_levels_one_is_just_the_root(demos):
    db = HierarchicalDatabase(DatabaseConfig(max_levels=1)).fit(demos)
    assert db.depth == 1
    assert db.levels[0].size == 1
    np.testing.assert_allclose(db.levels[0].transitions.toarray(), [[1.0]])


@pytest.mark.parametrize(
    "height",
    [
        lambda t: np.full(len(t), 0.3),
        lambda t: (0.1 + t * 1e-3) + 0.2 - t * 1e-3,  # 0.3 up to one ulp, as a frame transform leaves it
    ],
    ids=["exactly", "up to rounding"],
)
def test_a_human_axis_constant_over_all_demonstrations_is_not_standardised_by_rounding_noise(demos, height):
    """Its std is rounding noise (about 1e-15 or 1e-17, not 0): standardised by it, a live state a
    micron off the constant was 1e8 standard deviations from every node (one ulp apart, a nanometre
    off: 1e5), and recognition answered from the wrong node."""
    flat = [
        Demonstration.from_positions(
            d.name,
            np.column_stack([d.human_positions[:, 0], height(np.arange(len(d)) * d.period)]),
            d.robot_positions,
            d.period,
            d.human_axes,
            d.joint_names,
        )
        for d in demos
    ]
    db = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=6)).fit(flat[:-1])
    assert db.scaler.scale[2] == db.scaler.scale[3] == 1.0  # the height and its velocity
    observed = flat[-1].human[40:44]
    off = observed.copy()
    off[:, 2] += 1e-6
    sequences = []
    for window in (observed, off):
        recogniser = Recogniser(db, RecognitionConfig())
        for state in window:
            recogniser.observe(state)
        sequences.append(recogniser.recognise().sequence)
    np.testing.assert_array_equal(sequences[1], sequences[0])


def test_an_empty_database_says_it_is_not_fitted(tmp_path):
    """Its levels and t_D did; its samples, demonstrations, save and hdb_track's use raised AttributeError."""
    db = HierarchicalDatabase()
    for use in (
        lambda: db.n_samples,
        lambda: db.tasks,
        db.demonstrations,
        lambda: db.save(tmp_path / "empty.hdb"),
        lambda: HDBTrackMethod().use(db),
    ):
        with pytest.raises(NotFittedError, match="the database is empty: call fit"):
            use()
    with pytest.raises(AttributeError, match="no attribute 'level'"):
        db.level  # noqa: B018 - a name the database never has is an ordinary AttributeError


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("min_node_size", 50.0, "min_node_size must be an integer, got 50.0"),  # fitted and saved, then refused by load
        ("max_levels", True, "max_levels must be an integer, got True"),
        ("seed", -1, r"seed must be in \[0, 2\*\*32\)"),  # was scikit-learn's error from inside fit
        ("seed", 2**32, r"seed must be in \[0, 2\*\*32\)"),
        ("variability_threshold", "0.1", "variability_threshold must be a number"),
    ],
)
def test_a_config_value_of_the_wrong_type_or_range_is_refused_when_made(field, value, message):
    with pytest.raises(ValueError, match=message):
        DatabaseConfig(**{field: value})


def test_a_config_of_numpy_numbers_fits_saves_and_loads_as_one_of_python_numbers(demos, tmp_path):
    """np.int64(50) failed save with a bare TypeError (not JSON serializable)."""
    config = DatabaseConfig(min_node_size=np.int64(50), max_levels=np.int32(3), variability_threshold=np.float32(0.25))
    assert config == DatabaseConfig(min_node_size=50, max_levels=3, variability_threshold=float(np.float32(0.25)))
    assert type(config.min_node_size) is int and type(config.variability_threshold) is float
    saved = HierarchicalDatabase(config).fit(demos[:3]).save(tmp_path / "numpy.hdb")
    assert HierarchicalDatabase.load(saved).config == config
