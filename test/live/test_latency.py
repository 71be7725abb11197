"""Recent stage durations summarise as the medians, p99 and maxima of the last ``capacity`` answers."""

import threading

import numpy as np

from hdb_collab.live.latency import StageTimes


def test_the_summary_is_over_the_most_recent_answers_in_milliseconds():
    times = StageTimes(("queue_wait", "compute"), capacity=100)
    assert times.summary() == {}
    for k in range(300):  # only the last 100 count: 0.200 .. 0.299 s
        times.add(queue_wait=k / 1000, compute=2 * k / 1000)
    summary = times.summary()
    assert float(summary["queue_wait_ms_median"]) == np.median(np.arange(200, 300))
    assert float(summary["queue_wait_ms_max"]) == 299.0
    assert float(summary["compute_ms_p99"]) == round(float(np.percentile(2 * np.arange(200, 300), 99)), 3)
    assert set(summary) == {f"{s}_ms_{f}" for s in ("queue_wait", "compute") for f in ("median", "p99", "max")}


def test_answers_added_from_a_worker_thread_while_diagnostics_read_them_are_all_kept():
    times = StageTimes(("in_node",), capacity=10_000)

    def add():
        for k in range(5001):
            times.add(in_node=k * 1e-6)  # k microseconds: every answer distinct, a lost one moves the figures

    worker = threading.Thread(target=add)
    worker.start()
    while worker.is_alive():
        times.summary()
    worker.join()
    summary = times.summary()  # of 0, 1, ..., 5000 us: median 2500, 99th percentile 4950, max 5000
    assert (summary["in_node_ms_median"], summary["in_node_ms_p99"], summary["in_node_ms_max"]) == (
        "2.500",
        "4.950",
        "5.000",
    )
