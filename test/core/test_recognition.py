import numpy as np
import pytest

from hdb_collab.core import Recogniser, RecognitionConfig, RecognitionError
from hdb_collab.core.recognition import future_path, robot_path


def is_end_node(level, node):
    outgoing = level.transition_counts[node].copy()
    outgoing[node] = 0
    return level.end_count[node] > 0 and level.end_count[node] >= outgoing.max()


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
        rec.reset()
        for state in states:
            rec.observe(state)
        result = rec.recognise()
        assert result.level == database.depth
        np.testing.assert_array_equal(result.sequence, deepest.labels[rows])
        total += 1
    assert total > 50


def test_own_nodes_cost_no_more_than_the_recognised_sequence_plus_the_gap(database, demos):
    """With lambda = 0 the best cost is at most the distance of the window to its own nodes."""
    rec = Recogniser(database, RecognitionConfig(window=4, transition_weight=0.0, cut_off=50.0))
    for d, start, states in windows_of(database, demos, 4, stride=23):
        rec.reset()
        for state in states:
            rec.observe(state)
        result = rec.recognise()
        level = database.levels[result.level - 1]
        own = level.labels[database.offsets[d] + start : database.offsets[d] + start + 4]
        own_cost = np.linalg.norm(rec.window - level.human_mean_std[own], axis=1).sum()
        assert result.cost <= own_cost + 1e-9


def test_predicted_path_ends_where_demonstrations_end(database, demos):
    rec = Recogniser(database)
    ends = total = 0
    for _, _, states in windows_of(database, demos, 4, stride=11):
        rec.reset()
        for state in states:
            rec.observe(state)
        result = rec.recognise()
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
    for a, b in zip(path[:-1], path[1:], strict=True):
        outgoing = level.transition_counts[a].copy()
        outgoing[a] = 0
        outgoing[path[: list(path).index(a) + 1]] = 0
        assert outgoing[b] == outgoing.max() > 0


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
