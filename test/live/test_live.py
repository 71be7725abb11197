from dataclasses import replace

import numpy as np
import pytest

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, RecognitionConfig
from hdb_collab.core.cancel import Cancelled, cancellable
from hdb_collab.core.methods import HDBMethod
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.core.recognition import SearchConfigError
from hdb_collab.core.stream import HumanStream, StreamError
from hdb_collab.live.closed_loop import run_closed_loop
from hdb_collab.live.controller import check_joint_trajectory
from hdb_collab.live.planning import plan_trajectory
from hdb_collab.live.recognition import (
    HISTORY_SAMPLES,
    NS,
    LiveModel,
    LiveRecognition,
    expected_updates,
    method_for,
)
from hdb_collab.live.recorded_run import RecordedRun
from test.conftest import synthetic_demos

START = 1_700_000_000 * NS


def stamps_of(demo, start=START):
    return start + np.round(np.arange(len(demo)) * demo.period * NS).astype(np.int64)


def stream(live, demo, stamps=None):
    stamps = stamps_of(demo) if stamps is None else stamps
    return [live.push(s, p) for s, p in zip(stamps.tolist(), demo.human_positions, strict=True)]


def test_one_prediction_per_window_update_once_the_window_is_full(database, demos):
    model = LiveModel.of(database, "hdb", RecognitionConfig(window=4))
    updates = stream(LiveRecognition(model), demos[1])
    answered = np.array([u is not None for u in updates])
    # The first sample starts the stream and the second gives two states: the window of 4 fills at sample 3.
    assert not answered[:3].any() and answered[3:].all()
    np.testing.assert_array_equal(answered, expected_updates(stamps_of(demos[1]), database.t_D, 4))


def test_live_answers_equal_the_core_method_fed_by_the_stream(database, demos):
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    updates = stream(LiveRecognition(model), demos[0])
    reference = method_for(database, "hdb", RecognitionConfig())
    human_stream = HumanStream(database.t_D, 2)
    for i, (t, position) in enumerate(
        zip(np.arange(len(demos[0])) * demos[0].period, demos[0].human_positions, strict=True)
    ):
        for state in human_stream.push(t, position).states:
            reference.observe(state)
        if updates[i] is not None:
            expected = reference.predict(demos[0].robot[i]).robot_path
            np.testing.assert_array_equal(updates[i].prediction.robot_path.points, expected.points)


def test_bad_samples_raise_and_leave_the_stream_as_it_was(database, demos):
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    stream(live, demos[0])
    last = int(stamps_of(demos[0])[-1])
    for stamp, position, text, kind in (
        (last + 10**7, np.array([np.nan, 0.0]), "NaN", "NaN or infinite"),
        (last + 10**7, np.zeros(3), "shape", "shape"),
        (last - 10**7, np.zeros(2), "earlier", "backwards"),
        (last + 10**7, np.array([1e200, 0.0]), "refuses the human state", "by method"),
    ):
        with pytest.raises(StreamError, match=text) as refused:
            live.push(stamp, position)
        assert refused.value.kind == kind  # the recogniser's poses_rejected_<kind> counter
    assert live.push(last + 10**7, demos[0].human_positions[-1]) is not None


def test_a_swapped_model_answers_at_the_next_sample_even_with_another_period(database, demos):
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    live = LiveRecognition(model)
    stamps = stamps_of(demos[0])
    updates = [live.push(s, p) for s, p in zip(stamps[:60].tolist(), demos[0].human_positions[:60], strict=True)]
    assert updates[-1] is not None
    other = synthetic_demos(n_demos=4, seed=3, period=0.013)
    db2 = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=5)).fit(other)
    replayed = live.swap(LiveModel.of(db2, "hdb", RecognitionConfig(), label="b"))
    assert replayed >= 4 and live.ready and live.model.label == "b"
    after = live.push(int(stamps[60]) + 2 * 10**7, demos[0].human_positions[61])
    assert after is not None
    means = db2.levels[-1].robot_mean[:, 0::2]
    assert all(np.min(np.linalg.norm(means - p, axis=1)) < 1e-9 for p in after.prediction.robot_path.points)


def test_other_methods_are_fitted_on_the_model_demonstrations(database, demos):
    model = LiveModel.of(database, "mean", RecognitionConfig(window=2))
    updates = [u for u in stream(LiveRecognition(model), demos[0]) if u is not None]
    assert len(updates) == len(demos[0]) - 1
    with pytest.raises(ValueError, match="unknown method 'magic'"):
        method_for(database, "magic", RecognitionConfig())


def test_a_live_method_takes_its_hyper_parameters_from_options(database):
    model = LiveModel.of(database, "hdb_track", RecognitionConfig(), options=["blend_tasks=1", "", "sharpness=1.5"])
    assert (model.method.config.blend_tasks, model.method.config.sharpness) == (1, 1.5)
    with pytest.raises(ValueError, match="method hdb takes no method_options"):
        method_for(database, "hdb", RecognitionConfig(), ["window=3"])
    assert isinstance(method_for(database, "hdb", RecognitionConfig(), [""]), HDBMethod)


def test_planned_trajectories_suit_the_controller(database, demos):
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    update = [u for u in stream(live, demos[2]) if u is not None][30]
    trajectory = plan_trajectory(
        update.prediction.robot_path, database.joint_names, demos[2].robot_positions[34], np.zeros(2), 0.02
    )
    names = database.joint_names
    assert check_joint_trajectory(names, trajectory.times, trajectory.positions, trajectory.velocities) == []
    np.testing.assert_allclose(trajectory.positions[0], demos[2].robot_positions[34])


def test_the_closed_loop_moves_the_robot_along_the_demonstration(database, demos):
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    demo = demos[3]
    run = run_closed_loop(model, stamps_of(demo), demo.human_positions, demo.robot_positions[0], 0.02)
    assert run.updates == len(demo) - 3
    still = arc_length_mse(np.repeat(demo.robot_positions[:1], 10, axis=0), demo.robot_positions)
    assert arc_length_mse(run.positions, demo.robot_positions) < 0.2 * still


def test_expected_updates_skip_a_pose_stamped_before_the_one_before_it_as_the_live_worker_does(database, demos):
    """A reordered pose in a recorded run made the offline count raise and the whole analysis with it."""
    stamps = stamps_of(demos[1])
    stamps[[40, 41]] = stamps[[41, 40]]
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig(window=4)))
    answered = []
    for stamp, position in zip(stamps.tolist(), demos[1].human_positions, strict=True):
        try:
            answered.append(live.push(stamp, position) is not None)
        except StreamError:  # the live worker logs and skips it
            answered.append(False)
    assert not answered[41] and sum(answered) > 0.9 * len(stamps)
    np.testing.assert_array_equal(answered, expected_updates(stamps, database.t_D, 4))


def test_updates_missing_from_a_recorded_run_start_at_the_first_answered_pose_even_if_the_recorder_missed_it():
    """The only answered pose not in the bag made the analysis raise IndexError."""
    poses = np.arange(1, 11, dtype=np.int64) * 10_000_000  # 10 poses, 10 ms apart
    empty = np.zeros(0, dtype=np.int64)
    recorded = RecordedRun(
        pose_stamps=np.delete(poses, 4),  # the recorder lost pose 4, the one answered
        pose_received=np.delete(poses, 4),
        poses=np.zeros((9, 2)),
        path_stamps=poses[4:5],
        human_paths=[],
        trajectory_stamps=poses[4:5],
        trajectory_received=poses[4:5],
        trajectories=[],
        joint_stamps=empty,
        joint_positions=np.zeros((0, 2)),
        tasks=[],
    )
    no_path, no_trajectory = recorded.missing_updates(0.01, 1)
    # Counted from the pose after it, whose stream starts there: the poses after that went unanswered.
    np.testing.assert_array_equal(no_path, poses[6:])
    assert no_trajectory.size == 0


class RefusingHDB(HDBMethod):
    """HDB that refuses, as a method refuses a state too far off, every state beyond ``limit``."""

    limit = 100.0

    def observe(self, human_state):
        if np.abs(human_state[0::2]).max() > self.limit:
            raise ValueError("human state is too far from the model")
        super().observe(human_state)


def refusing(database) -> LiveModel:
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    return replace(model, method=RefusingHDB(recognition=RecognitionConfig()).use(database))


@pytest.mark.parametrize("method", ["hdb", "hdb_track"])
def test_a_pose_the_method_refuses_is_refused_like_a_bad_sample_and_the_poses_after_it_answer_as_without_it(
    database, demos, method
):
    """A finite pose so far off that its squared distance overflows: the method refused it after the
    stream had taken it, so the error escaped the batch and the next poses' velocities overflowed too."""
    demo, stamps = demos[0], stamps_of(demos[0])
    config = RecognitionConfig()
    live, reference = (LiveRecognition(LiveModel.of(database, method, config)) for _ in range(2))
    for k in range(60):
        live.push(int(stamps[k]), demo.human_positions[k])
        reference.push(int(stamps[k]), demo.human_positions[k])
    with pytest.raises(StreamError, match="refuses the human state: .*too far"):
        live.push(int(stamps[60]) - 1, np.array([1e200, 0.0]))
    for k in range(60, 80):
        answer = live.push(int(stamps[k]), demo.human_positions[k])
        expected = reference.push(int(stamps[k]), demo.human_positions[k])
        np.testing.assert_array_equal(answer.prediction.robot_path.points, expected.prediction.robot_path.points)


def test_a_pose_the_method_refuses_after_taking_part_of_it_starts_the_window_over(database, demos):
    """The states between the last pose and a far one stamped later: the first taken, a later one refused.
    The stream is left as it was and the window, holding part of the refused pose, starts over."""
    demo, stamps = demos[0], stamps_of(demos[0])
    live = LiveRecognition(refusing(database))
    for k in range(60):
        live.push(int(stamps[k]), demo.human_positions[k])
    far = int(stamps[59]) + int(10 * database.t_D * NS)  # ten states toward the far pose, within the gap bound
    with pytest.raises(StreamError, match="refuses the human state"):
        live.push(far, demo.human_positions[59] + 5 * RefusingHDB.limit)
    answered = [live.push(int(stamps[k]), demo.human_positions[k]) is not None for k in range(60, 70)]
    assert answered == [False] * 3 + [True] * 7  # the window of 4 fills again, from the stream as it was


def test_a_swap_skips_the_recent_poses_the_new_models_method_refuses(database, demos):
    demo, stamps = demos[0], stamps_of(demos[0])
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    offset = np.array([2 * RefusingHDB.limit, 0.0])  # far, yet comparable for the plain model
    for k in range(40):
        live.push(int(stamps[k]), demo.human_positions[k] + (offset if k >= 30 else 0.0))
    assert live.swap(refusing(database)) == 30  # a state a pose before the far ones (two the second), none after
    reference = LiveRecognition(refusing(database))
    for k in [*range(30), 40]:
        expected = reference.push(int(stamps[k]), demo.human_positions[k])
    answer = live.push(int(stamps[40]), demo.human_positions[40])  # back near the demonstrations
    np.testing.assert_array_equal(answer.prediction.robot_path.points, expected.prediction.robot_path.points)


def test_poses_repeating_a_stamp_are_not_kept_for_a_swap_to_replay(database, demos, monkeypatch):
    """An unstamped publisher (every stamp 0) or a frozen tracker repeats one stamp forever: such poses
    add no instant, and kept they grew the history without bound and a swap replayed them all."""
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    stream(live, demos[0])
    last, position = int(stamps_of(demos[0])[-1]), demos[0].human_positions[-1]
    for _ in range(5000):
        live.observe(last, position)
    new, pushed, push = LiveModel.of(database, "hdb", RecognitionConfig()), [], HumanStream.push
    monkeypatch.setattr(HumanStream, "push", lambda self, *sample: pushed.append(sample) or push(self, *sample))
    live.swap(new)
    assert 0 < len(pushed) <= 1 + round(live.history / database.t_D)  # the last second, each stamp once


def test_the_history_a_swap_replays_is_bounded_however_close_the_stamps(database, demos, monkeypatch):
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    start, position = int(stamps_of(demos[0])[0]), demos[0].human_positions[0]
    for k in range(3 * HISTORY_SAMPLES):
        live.observe(start + k, position)  # a nanosecond apart: all within the history's second
    new, pushed, push = LiveModel.of(database, "hdb", RecognitionConfig()), [], HumanStream.push
    monkeypatch.setattr(HumanStream, "push", lambda self, *sample: pushed.append(sample) or push(self, *sample))
    live.swap(new)
    assert len(pushed) == HISTORY_SAMPLES


def test_making_a_live_model_can_be_stopped_during_its_calibration(database):
    """hdb's fit checks nothing; the calibration's 300 predictions took 10 s with an exhaustive window
    of 10, and a node stopped while loading waited for them all."""
    calls = []
    with cancellable(lambda: calls.append(1) or len(calls) > 2), pytest.raises(Cancelled, match="calibrating"):
        LiveModel.of(database, "hdb", RecognitionConfig())


def test_a_swap_to_a_model_reading_other_axes_or_another_frame_replays_nothing(database, demos):
    """x, y replayed as x, z (or in another frame) would be states of another movement."""
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    stamps = stamps_of(demos[0])
    for other in (replace(model, human_axes=("x", "z")), replace(model, frame_id="camera")):
        live = LiveRecognition(model)
        for k in range(60):
            live.push(int(stamps[k]), demos[0].human_positions[k])
        assert live.swap(other) == 0 and not live.ready
        answers = [live.push(int(stamps[k]), demos[0].human_positions[k]) for k in range(60, 70)]
        assert [a is not None for a in answers] == [False] * 3 + [True] * 7  # filled from the next samples


def test_a_window_longer_than_the_models_longest_demonstration_is_refused_for_every_method(database, demos):
    """No window of the demonstrations is that long: the cost scale was silently 1 (``max_cost`` meant
    nothing), and the first answer waited for that many states of poses without a gap."""
    longest = max(len(demo) for demo in demos)
    reason = rf"window {longest + 1} is longer than the model's longest demonstration, {longest} states"
    for method in ("hdb", "mean"):
        with pytest.raises(SearchConfigError, match=reason):
            LiveModel.of(database, method, RecognitionConfig(window=longest + 1))
    model = LiveModel.of(database, "hdb", RecognitionConfig(window=longest))
    assert model.longest_demonstration == longest and model.cost_scale != 1.0  # calibrated on its one window
