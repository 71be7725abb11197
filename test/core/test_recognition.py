from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_array

from hdb_collab.core import (
    DatabaseConfig,
    HierarchicalDatabase,
    Recogniser,
    RecognitionConfig,
    RecognitionError,
)
from hdb_collab.core.recognition import future_path, robot_path
from test.core.test_database import small_random_demos


def is_end_node(level, node):
    outgoing = level.transition_counts.toarray()[node]
    outgoing[node] = 0
    return level.end_count[node] > 0 and level.end_count[node] >= outgoing.max()


def assert_follows_the_future_path_rule(level, node, path):
    """DESIGN.md 3, "Future human path", checked step by step: ``path`` starts at ``node`` and stops at
    the first node where demonstrations end (end count >= its largest non-self outgoing count, the first
    node included) or from which no node off the path is reached; until then each next node is one of
    the most probable non-self transitions to a node not on the path yet (which of equals is not said)."""
    path = [int(v) for v in path]
    assert path[0] == node, f"the path starts at node {path[0]}, not at {node}"
    counts = level.transition_counts.toarray()
    for i, here in enumerate(path):
        outgoing = {j: int(c) for j, c in enumerate(counts[here]) if j != here}
        ends = level.end_count[here] >= max(outgoing.values(), default=0)
        ahead = {j: c for j, c in outgoing.items() if c > 0 and j not in path[: i + 1]}
        if ends or not ahead:
            assert i == len(path) - 1, f"{path}: goes on from node {here} (ends: {ends}, successors: {ahead})"
            return
        assert i + 1 < len(path), f"{path}: stops at node {here}, which demonstrations leave for {ahead}"
        assert ahead.get(path[i + 1], 0) == max(ahead.values()), f"{path}: from node {here}, counts {ahead}"


def recognised(rec, states):
    """The recognition of a window of ``states`` alone (the recogniser reset first)."""
    rec.reset()
    for state in states:
        rec.observe(state)
    return rec.recognise()


def windows_of(database, demos, window, stride=7):
    for d, demo in enumerate(demos):
        for start in range(0, len(demo) - window, stride):
            yield d, start, demo.human[start : start + window]


def test_training_windows_are_recognised_as_their_own_nodes(database, demos):
    """A window of training samples, each nearest its own node's mean, is recognised as those nodes.

    (K-means cells are split pairwise, so a boundary sample can sit nearer a cousin's mean than
    its own; such windows are ambiguous by construction and covered by the cost test below.)
    """
    rec = Recogniser(database, RecognitionConfig(window=4, transition_weight=0.0, cut_off=100.0))
    z = database.scaler.transform(database.human)
    deepest = database.levels[-1]
    nearest = np.argmin(np.linalg.norm(z[:, None, :] - deepest.human_mean_std[None], axis=2), axis=1)
    unambiguous = nearest == deepest.labels
    total = 0
    for d, start, states in windows_of(database, demos, 4):
        rows = slice(database.offsets[d] + start, database.offsets[d] + start + 4)
        if not unambiguous[rows].all():
            continue
        result = recognised(rec, states)
        assert result.level == database.depth
        np.testing.assert_array_equal(result.sequence, deepest.labels[rows])
        total += 1
    assert total > 50


def test_own_nodes_cost_no_more_than_the_recognised_sequence_plus_the_gap(database, demos):
    """With lambda = 0 the best cost is at most the distance of the window to its own nodes."""
    rec = Recogniser(database, RecognitionConfig(window=4, transition_weight=0.0, cut_off=50.0))
    for d, start, states in windows_of(database, demos, 4, stride=23):
        result = recognised(rec, states)
        level = database.levels[result.level - 1]
        own = level.labels[database.offsets[d] + start : database.offsets[d] + start + 4]
        own_cost = np.linalg.norm(rec.window - level.human_mean_std[own], axis=1).sum()
        assert result.cost <= own_cost + 1e-9


def test_predicted_path_ends_where_demonstrations_end(database, demos):
    rec = Recogniser(database)
    ends = total = 0
    for _, _, states in windows_of(database, demos, 4, stride=11):
        result = recognised(rec, states)
        level = database.levels[result.level - 1]
        assert len(set(result.human_path.tolist())) == len(result.human_path)  # never revisits
        ends += is_end_node(level, result.human_path[-1])
        total += 1
    assert ends == total


def test_future_path_follows_the_most_probable_non_self_transition(database):
    level_index = database.depth - 1
    level = database.levels[level_index]
    start = int(np.argmax(level.start_count))
    path = future_path(database, level_index, start)
    counts = level.transition_counts.toarray()
    for a, b in zip(path[:-1], path[1:], strict=True):
        outgoing = counts[a].copy()
        outgoing[a] = 0
        outgoing[path[: list(path).index(a) + 1]] = 0
        assert outgoing[b] == outgoing.max() > 0


def test_the_future_path_of_every_node_of_every_level_follows_the_design_rule(database):
    for index, level in enumerate(database.levels):
        for node in range(level.size):
            assert_follows_the_future_path_rule(level, node, future_path(database, index, node))


@settings(max_examples=15, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_demos=st.integers(1, 5),
    dims=st.integers(1, 3),
    min_node_size=st.integers(2, 8),
    max_levels=st.integers(2, 6),
)
def test_the_future_path_of_every_node_of_small_random_trees_follows_the_design_rule(
    seed, n_demos, dims, min_node_size, max_levels
):
    """Short demonstrations give small counts: many nodes where as many demonstrations end as leave by
    the likeliest transition, or somewhat fewer, and recognised nodes that are such nodes themselves."""
    config = DatabaseConfig(min_node_size=min_node_size, max_levels=max_levels, kmeans_restarts=1)
    db = HierarchicalDatabase(config).fit(small_random_demos(seed, n_demos, dims))
    for index, level in enumerate(db.levels):
        for node in range(level.size):
            assert_follows_the_future_path_rule(level, node, future_path(db, index, node))


def database_of_counts(transition_counts, end_count):
    """A stand-in database of one level: the parts the future path reads, from made-up counts."""
    counts = csr_array(np.array(transition_counts))
    return SimpleNamespace(
        levels=[SimpleNamespace(size=counts.shape[0], transition_counts=counts, end_count=np.array(end_count))]
    )


# 0 -> 1 -> 2: three pairs counted on each transition, and some dwelling on each node
CHAIN = [[5, 3, 0], [0, 4, 3], [0, 0, 6]]


@pytest.mark.parametrize(
    ("end_count", "start", "expected"),
    [
        ([0, 3, 3], 0, [0, 1]),  # as many end in node 1 as leave it for node 2: it is where they end
        ([0, 2, 3], 0, [0, 1, 2]),  # fewer end there (two of three): the path goes on
        ([0, 3, 3], 1, [1]),  # the recognised node is itself such a node: the path is that node alone
        ([0, 0, 0], 2, [2]),  # no successor and no end (no end count, no outgoing count): that node alone
    ],
    ids=["as many end as leave: stops", "fewer end: goes on", "the first node ends: stops there", "no successor"],
)
def test_the_future_path_stops_at_the_first_node_whose_end_count_is_at_least_its_largest_outgoing_count(
    end_count, start, expected
):
    np.testing.assert_array_equal(future_path(database_of_counts(CHAIN, end_count), 0, start), expected)


def test_the_recognised_path_starts_at_the_last_node_of_the_recognised_sequence(database, demos):
    """The person is in the window's newest node; a path from its oldest would replay what was done.

    (Pure distance, lambda = 0: with lambda = 1 the windows of these demos stay in one node.)
    """
    rec = Recogniser(database, RecognitionConfig(transition_weight=0.0))
    moved = 0
    for _, _, states in windows_of(database, demos, 4, stride=5):
        result = recognised(rec, states)
        level = database.levels[result.level - 1]
        assert_follows_the_future_path_rule(level, result.sequence[-1], result.human_path)
        np.testing.assert_array_equal(result.human_path_states, level.human_mean[result.human_path])
        np.testing.assert_array_equal(result.robot_path.points, level.robot_mean[result.human_path][:, 0::2])
        moved += result.sequence[0] != result.sequence[-1]
    assert moved > 20  # windows through two nodes: a path from the oldest would start elsewhere


def test_robot_path_times_follow_node_durations(database):
    level_index = database.depth - 1
    level = database.levels[level_index]
    nodes = future_path(database, level_index, int(np.argmax(level.start_count)))
    path = robot_path(database, level_index, nodes)
    t_v = level.count[nodes] / level.passes[nodes] * database.t_D
    assert path.times[0] == 0.0
    np.testing.assert_allclose(np.diff(path.times), (t_v[:-1] + t_v[1:]) / 2)
    np.testing.assert_allclose(path.points, level.robot_mean[nodes][:, 0::2])
    assert path.duration == pytest.approx(path.times[-1] + t_v[-1] / 2)


def test_short_windows_work_before_the_window_fills(database, demos):
    rec = Recogniser(database, RecognitionConfig(window=4))
    with pytest.raises(RecognitionError, match="no human state"):
        rec.recognise()
    rec.observe(demos[0].human[0])
    result = rec.recognise()
    assert result.sequence.shape == (1,)


def test_bad_observations_are_refused(database):
    rec = Recogniser(database)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        rec.observe(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        rec.observe(np.array([0.0, np.nan, 0.0, 0.0]))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"window": 0}, "window"),
        ({"solver": "greedy"}, "unknown solver"),
        ({"cut_off": -1.0}, "cut_off"),
        ({"transition_weight": np.nan}, "transition_weight"),
        ({"start_level": 0}, "start_level"),
    ],
)
def test_invalid_recognition_configs_are_refused(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        RecognitionConfig(**kwargs)
