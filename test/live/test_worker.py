"""Newest wins in the ROS-free live layer: every pose observed, one prediction per batch, swaps between batches."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core import RecognitionConfig
from hdb_collab.core.methods import HDBMethod
from hdb_collab.live.recognition import NS, ConfidenceGate, LiveModel, LiveRecognition
from hdb_collab.live.worker import (
    LatestSlot,
    LatestWorker,
    PoseInbox,
    RecognitionWorker,
    Sample,
    SurvivingThread,
    process_batch,
)
from test.conftest import synthetic_demos
from test.live.test_live import START, stamps_of
from test.nodes.conftest import wait_for


class SlowHDB(HDBMethod):
    """HDB whose predictions take ``delay`` seconds and who records what it observed and predicted."""

    def __init__(self, delay: float, **kwargs) -> None:
        super().__init__(**kwargs)
        self.delay, self.observed, self.predicting = delay, 0, False
        self.tag = ""

    def observe(self, state):
        assert not self.predicting, "observed during a prediction"
        self.observed += 1
        super().observe(state)

    def predict(self, robot_state):
        self.predicting = True
        time.sleep(self.delay)
        try:
            prediction = super().predict(robot_state)
        finally:
            self.predicting = False
        prediction.info["model"] = self.tag
        return prediction


def slow_model(database, delay: float, tag: str = "") -> LiveModel:
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    method = SlowHDB(delay, recognition=RecognitionConfig()).use(database)
    method.tag = tag
    return replace(model, method=method, label=tag)


def samples_of(demo, start=START):
    return [Sample(int(s), p) for s, p in zip(stamps_of(demo, start).tolist(), demo.human_positions, strict=True)]


def test_a_batch_observes_every_sample_and_predicts_once_for_the_newest(database, demos):
    samples = samples_of(demos[0])
    reference = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    answers = [reference.push(s.stamp_ns, s.position) for s in samples[:40]]
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    batch = process_batch(live, samples[:40], lambda: None)
    assert batch.samples == 40 and batch.updates == sum(a is not None for a in answers) == live.updates
    assert batch.superseded == batch.updates - 1
    assert batch.newest.stamp_ns == samples[39].stamp_ns
    # The one answer is the one a caller that kept up would have given for the newest pose.
    np.testing.assert_array_equal(batch.prediction.robot_path.points, answers[39].prediction.robot_path.points)


def test_a_batch_whose_last_pose_restarts_the_window_supersedes_its_updates_instead_of_failing(database, demos):
    """Poses of a window, then one after a gap (a stalled tracker): the window they updated is gone."""
    samples = samples_of(demos[0])[:30]
    after_gap = Sample(samples[-1].stamp_ns + int(20 * database.t_D * NS), samples[-1].position)
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    batch = process_batch(live, samples + [after_gap], lambda: None)
    assert batch.error is None and batch.prediction is None and batch.newest is None
    assert batch.restarted == 1 and batch.updates > 0 and batch.superseded == batch.updates
    # Poses after the gap are answered again, in the same batch or the next.
    more = [Sample(after_gap.stamp_ns + int(k * database.t_D * NS), s.position) for k, s in enumerate(samples, 1)]
    batch = process_batch(live, more, lambda: None)
    assert batch.error is None and batch.prediction is not None
    assert batch.superseded == batch.updates - 1


def test_rejected_samples_are_reported_and_the_rest_observed(database, demos):
    samples = samples_of(demos[0])[:20]
    bad = [Sample(samples[5].stamp_ns + 1, np.array([np.nan, 0.0])), Sample(samples[3].stamp_ns, np.zeros(2))]
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    batch = process_batch(live, samples[:10] + bad + samples[10:], lambda: None)
    assert [refusal.kind for _, refusal in batch.rejected] == ["NaN or infinite", "backwards"]
    assert batch.prediction is not None and batch.newest is samples[-1]


def test_samples_read_as_other_axes_than_the_models_are_refused(database, demos):
    """Poses queued before a swap to a model of other axes were read as the old model's axes."""
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    samples = [replace(s, axes=live.model.human_axes) for s in samples_of(demos[0])[:20]]
    stale = [replace(s, axes=("x", "z")) for s in samples[10:12]]
    batch = process_batch(live, samples[:10] + stale + samples[12:], lambda: None)
    assert [(sample, refusal.kind) for sample, refusal in batch.rejected] == [(s, "other axes") for s in stale]
    assert "read as ['x', 'z'] for the model before, the model in use reads ['x', 'y']" in str(batch.rejected[0][1])
    assert batch.prediction is not None and batch.newest is samples[-1]


def test_samples_queued_in_another_frame_than_the_one_expected_now_are_refused(database, demos):
    """Poses checked against the frame of the model before a swap to one of another frame (same axes)
    went into the new model's window."""
    live = LiveRecognition(LiveModel.of(database, "hdb", RecognitionConfig()))
    samples = [replace(s, frame_id="world") for s in samples_of(demos[0])[:20]]
    stale = [replace(s, frame_id="camera") for s in samples[10:12]]
    batch = process_batch(live, samples[:10] + stale + samples[12:], lambda: None, frame="world")
    assert [(sample, refusal.kind) for sample, refusal in batch.rejected] == [(s, "other frame") for s in stale]
    assert "frame_id 'camera', taken for the frame before, the frame now expected is 'world'" in str(
        batch.rejected[0][1]
    )
    assert batch.prediction is not None and batch.newest is samples[-1]
    later = [replace(s, frame_id="camera") for s in samples_of(demos[0])[20:22]]
    assert not process_batch(live, later, lambda: None).rejected  # no frame expected: any is taken


class BuggyHDB(HDBMethod):
    """HDB with a bug in its prediction: not the RecognitionError or ValueError of a refused window."""

    def predict(self, robot_state):
        raise IndexError("index 7 is out of bounds for axis 0 with size 7")


def test_a_prediction_raising_any_exception_is_a_failed_update(database, demos):
    """A method's bug escaped the batch, whose updates then counted in no category (lost)."""
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    live = LiveRecognition(replace(model, method=BuggyHDB(recognition=RecognitionConfig()).use(database)))
    batch = process_batch(live, samples_of(demos[0])[:20], lambda: None)
    assert batch.prediction is None and batch.updates > 0
    assert batch.error == "IndexError: index 7 is out of bounds for axis 0 with size 7"


def test_a_surviving_thread_reports_every_failure_at_once_and_counts_them_all():
    """Kept silently (only the last ten), a bug showed in the log at shutdown, and the count stopped at 10."""
    reported = []

    class Failing(SurvivingThread):
        def step(self):
            raise KeyError(len(reported))

    thread = Failing("failing", lambda: None, on_failure=reported.append).start()
    wait_for(lambda: len(reported) >= 12, 10, "twelve failures")
    thread.stop()
    assert thread.failed == len(reported) >= 12 and len(thread.failures) == 10
    assert reported[:2] == ["KeyError: 0", "KeyError: 1"] and thread.failures[-1] == reported[-1]
    assert thread.survived == f"survived {thread.failed} exceptions, the newest {reported[-1]}"


def test_the_inbox_is_bounded_and_counts_what_it_drops():
    inbox = PoseInbox(capacity=3)
    for k in range(5):
        inbox.put(Sample(k, np.zeros(2)))
    assert inbox.overflowed == 2 and [s.stamp_ns for s in inbox.take_all(0.0)] == [2, 3, 4]
    assert inbox.take_all(0.01) == [] and inbox.largest == 3


def test_a_slow_worker_answers_the_newest_pose_and_its_latency_stays_bounded(database):
    """1 kHz poses, 20 ms per prediction: most updates are superseded, none queues up, every pose is observed."""
    model = slow_model(database, delay=0.02)
    live = LiveRecognition(model)
    inbox = PoseInbox()
    answered: list[tuple[int, float]] = []
    counted = {"updates": 0, "superseded": 0}

    def on_batch(batch):
        counted["updates"] += batch.updates
        counted["superseded"] += batch.superseded
        if batch.prediction is not None:
            answered.append((batch.newest.stamp_ns, time.monotonic()))

    worker = RecognitionWorker(inbox, lambda: live, lambda: None, on_batch).start()
    demo = synthetic_demos(1, seed=3, period=database.t_D)[0]
    sent: dict[int, float] = {}
    began = time.monotonic()
    for k in range(1500):
        delay = began + k / 1000 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        position = demo.human_positions[min(k * len(demo) // 1500, len(demo) - 1)]
        stamp = START + k * NS // 1000
        sent[stamp] = time.monotonic()
        inbox.put(Sample(stamp, position))
    states = int(np.floor(1.499 / database.t_D + 1e-9)) + 1  # every grid instant of the poses

    def done() -> bool:  # every pose taken, every state observed, and the batch that observed the last handed on
        return not len(inbox) and model.method.observed >= states and counted["updates"] == live.updates

    wait_for(done, 10, "the worker through every pose")
    worker.stop()
    assert worker.failures == []
    assert model.method.observed == states
    assert counted["updates"] == live.updates == len(answered) + counted["superseded"]
    assert counted["superseded"] > len(answered)  # it fell behind, by design
    latencies = np.array([t - sent[stamp] for stamp, t in answered])
    assert np.median(latencies) < 0.1 and latencies.max() < 0.5  # not the 1.5 s a queue would build


def test_a_model_swapped_while_predicting_takes_effect_between_batches(database):
    live = LiveRecognition(slow_model(database, delay=0.005, tag="a"))
    inbox = PoseInbox()
    pending: list[LiveModel] = []
    lock = threading.Lock()
    seen: list[str] = []

    def before_batch():
        with lock:
            if pending:
                live.swap(pending.pop())

    def on_batch(batch):
        if batch.prediction is not None:
            seen.append(batch.prediction.info["model"])

    worker = RecognitionWorker(inbox, lambda: live, lambda: None, on_batch, before_batch=before_batch).start()
    demo = synthetic_demos(1, seed=4, period=database.t_D)[0]
    for k, position in enumerate(demo.human_positions):
        inbox.put(Sample(START + k * int(database.t_D * NS), position))
        time.sleep(database.t_D / 2)  # poses streaming at twice the model's rate
        if k == len(demo) // 2:
            with lock:
                pending.append(slow_model(database, delay=0.005, tag="b"))
    wait_for(lambda: not len(inbox) and "b" in seen, 10, "an answer of the swapped-in model")
    worker.stop()
    assert worker.failures == []  # SlowHDB asserts no observation ever ran during its prediction
    switch = seen.index("b")
    assert set(seen[:switch]) == {"a"} and set(seen[switch:]) == {"b"} and switch > 10


def test_the_confidence_gate_withholds_far_poses_and_asks_for_one_hold(database, demos):
    model = LiveModel.of(database, "hdb", RecognitionConfig())
    live = LiveRecognition(model)
    gate = ConfidenceGate(max_cost=2.5)
    verdicts = []
    span = np.ptp(demos[1].human_positions, axis=0)
    for k, (stamp, position) in enumerate(zip(stamps_of(demos[1]).tolist(), demos[1].human_positions, strict=True)):
        far = 60 <= k < 90
        update = live.push(stamp, position + (3 * span if far else 0))
        if update is not None:
            verdicts.append((far, gate.judge(model, update.prediction, live.recent_states)))
    near = [v for far, v in verdicts if not far]
    away = [v for far, v in verdicts if far]
    assert all(v.confident for v in near[:50]) and max(v.cost for v in near[:50]) < 2.5
    assert sum(not v.confident for v in away) >= len(away) - 4  # the window needs a few states to leave
    assert sum(v.lost for _, v in verdicts) == 1 and gate.withheld >= len(away) - 4
    with pytest.raises(ValueError, match="max_cost"):
        ConfidenceGate(-1.0)


class CostIs:
    """A stand-in model whose cost per state is the "prediction" itself (a float)."""

    @staticmethod
    def cost_per_state(prediction, recent_states):
        return prediction


def test_a_cost_hovering_at_max_cost_loses_confidence_once():
    """2.95, 3.05, 2.95, ... at max_cost 3: one hold, then withheld until the cost falls to regain * max_cost."""
    gate = ConfidenceGate(3.0)
    verdicts = [gate.judge(CostIs, cost, None) for cost in [2.95, 3.05] * 20]
    assert verdicts[0].confident and not verdicts[1].confident
    assert sum(v.lost for v in verdicts) == 1 and gate.low and gate.withheld == 39
    assert not gate.judge(CostIs, 2.5, None).confident  # above 0.8 * 3
    assert gate.judge(CostIs, 2.4, None).confident and not gate.low and gate.threshold == 3.0
    with pytest.raises(ValueError, match="regain"):
        ConfidenceGate(3.0, regain=0.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 6.0, allow_nan=False), min_size=1, max_size=60),
    st.floats(0.1, 1.0),
)
def test_confidence_is_lost_above_max_cost_and_regained_only_at_regain_times_it(costs, regain):
    gate = ConfidenceGate(3.0, regain=regain)
    low = False
    for cost in costs:
        verdict = gate.judge(CostIs, cost, None)
        assert verdict.confident == (cost <= (regain * 3.0 if low else 3.0))
        assert verdict.lost == (not low and not verdict.confident)  # a hold only when confidence is first lost
        low = not verdict.confident
    assert gate.low == low


def test_the_cost_of_a_method_without_one_is_the_distance_to_the_nearest_node(database, demos):
    model = LiveModel.of(database, "mean", RecognitionConfig())
    live = LiveRecognition(model)
    for stamp, position in zip(stamps_of(demos[0]).tolist()[:30], demos[0].human_positions[:30], strict=True):
        update = live.push(stamp, position)
    near = model.cost_per_state(update.prediction, live.recent_states)
    far = model.cost_per_state(update.prediction, live.recent_states + 100.0)
    assert update.prediction.cost is None and near < 1.0 < 5.0 < far


def test_the_latest_slot_keeps_the_newest_and_counts_the_rest():
    slot = LatestSlot()
    handled = []
    worker = LatestWorker(slot, handled.append)
    for k in range(5):
        slot.put(k)
    assert worker.step() and handled == [4] and slot.superseded == 4
    assert not worker.step()


def test_a_shorter_min_period_applies_at_once_and_stop_ends_a_long_wait():
    """Set to 600 s and back to 0, the worker slept out the 600 s before it read 0 again."""
    slot, handled, period = LatestSlot(), [], [600.0]
    worker = LatestWorker(slot, handled.append, lambda: period[0]).start()
    slot.put(1)
    wait_for(lambda: handled == [1], 10, "the first item handled")
    slot.put(2)
    time.sleep(0.1)  # a while for a wrong worker to take it: nothing to wait for when it is right
    assert handled == [1]  # waiting out the 600 s
    period[0] = 0.0
    worker.wake()
    wait_for(lambda: handled == [1, 2], 10, "the worker no longer waiting out the old period")
    worker.stop()
    waiting = LatestWorker(slot, handled.append, lambda: 600.0).start()
    slot.put(3)
    wait_for(lambda: handled == [1, 2, 3], 10, "the item handled")
    time.sleep(0.1)  # into its wait of the 600 s (stopped sooner, it ends no wait: weaker, not wrong)
    started = time.monotonic()
    waiting.stop()
    assert not waiting.alive and time.monotonic() - started < 1.0


def test_the_cost_scale_skips_windows_the_method_refuses(database, demos):
    """A window the method cannot answer (an exhaustive search too large) is no evidence of the
    demonstrations' cost: calibration skips it instead of refusing the model."""
    model = LiveModel.of(database, "hdb", RecognitionConfig())

    class RefusesEveryOther:
        def __init__(self, method):
            self.method, self.calls, self.costs = method, 0, []

        def __getattr__(self, name):
            return getattr(self.method, name)

        def predict(self, robot_state):
            self.calls += 1
            if self.calls % 2:
                raise ValueError("exhaustive search over too many sequences")
            prediction = self.method.predict(robot_state)
            self.costs.append(prediction.cost)
            return prediction

    refusing = replace(model, method=RefusesEveryOther(model.method))
    scale = refusing.calibrate(database.demonstrations())
    answered = refusing.method.costs
    assert refusing.method.calls > 100 and len(answered) == refusing.method.calls // 2
    # The answered windows' cost per state, not the fallback of no evidence (1.0, within 2 x here).
    assert scale == pytest.approx(np.percentile(np.array(answered) / model.window, 99), rel=1e-12) and scale != 1.0
