from collections import Counter

import numpy as np
import pytest

from hdb_collab.core import DatabaseConfig, Demonstration, HierarchicalDatabase, Recogniser, RecognitionConfig
from hdb_collab.core.database import NotFittedError, _variability
from hdb_collab.core.tracking import HDBTrackMethod


def members(level, node):
    return np.flatnonzero(level.labels == node)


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
        np.testing.assert_array_equal(level.transition_counts, pairs)
        np.testing.assert_allclose(level.transitions.sum(axis=1), 1.0)
        seen = pairs.sum(axis=1) > 0
        np.testing.assert_allclose(level.transitions[seen], pairs[seen] / pairs[seen].sum(axis=1, keepdims=True))


def test_building_twice_gives_identical_models(demos):
    config = DatabaseConfig(min_node_size=10, max_levels=6, seed=3)
    a = HierarchicalDatabase(config).fit(demos)
    b = HierarchicalDatabase(config).fit(demos)
    assert a.depth == b.depth
    for la, lb in zip(a.levels, b.levels, strict=True):
        for field, value in vars(la).items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, getattr(lb, field), err_msg=field)


def test_max_levels_one_is_just_the_root(demos):
    db = HierarchicalDatabase(DatabaseConfig(max_levels=1)).fit(demos)
    assert db.depth == 1
    assert db.levels[0].size == 1
    np.testing.assert_allclose(db.levels[0].transitions, [[1.0]])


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
