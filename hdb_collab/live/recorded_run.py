"""What a live run did, read back from the bag ``hdb_record`` made of it.

Stamps are integer nanoseconds. The pose-to-trajectory latency is the recorder's receive time of
a joint trajectory minus its receive time of the pose with the same header stamp (one clock).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdb_collab.bags import read_messages
from hdb_collab.live.controller import check_joint_trajectory
from hdb_collab.live.conversions import NS, joint_trajectory_arrays, pose_position, stamp_ns
from hdb_collab.live.recognition import expected_updates

TOPICS = ("/human/pose", "/hdb/robot_path", "/hdb/human_path", "/hdb/task", "/joint_trajectory", "/joint_states")


@dataclass(frozen=True, eq=False)
class RecordedRun:
    pose_stamps: np.ndarray  # (N,) header stamps
    pose_received: np.ndarray  # (N,) recorder receive times
    poses: np.ndarray  # (N, len(axes))
    path_stamps: np.ndarray  # (P,)
    human_paths: list[np.ndarray]  # predicted human positions, one (L, len(axes)) per path
    trajectory_stamps: np.ndarray  # (T,)
    trajectory_received: np.ndarray  # (T,)
    trajectories: list[tuple[list[str], np.ndarray, np.ndarray, np.ndarray | None]]
    joint_stamps: np.ndarray  # (S,)
    joint_positions: np.ndarray  # (S, J)
    tasks: list[str]  # the tasks announced on hdb/task, in order (each a change of the recognised task)

    @classmethod
    def read(cls, bag: str | Path, axes: tuple[str, ...], joints: tuple[str, ...]) -> RecordedRun:
        by_topic: dict[str, list] = {topic: [] for topic in TOPICS}
        for message in read_messages(bag):
            if message.topic in by_topic:
                by_topic[message.topic].append((message.timestamp, message.decode()))
        poses = by_topic["/human/pose"]
        paths = by_topic["/hdb/human_path"]
        trajectories = by_topic["/joint_trajectory"]
        states = [(t, m) for t, m in by_topic["/joint_states"] if list(m.name) == list(joints)]
        return cls(
            pose_stamps=np.array([stamp_ns(m.header.stamp) for _, m in poses], dtype=np.int64),
            pose_received=np.array([t for t, _ in poses], dtype=np.int64),
            poses=np.array([pose_position(m, axes) for _, m in poses]).reshape(-1, len(axes)),
            path_stamps=np.array([stamp_ns(m.header.stamp) for _, m in by_topic["/hdb/robot_path"]], dtype=np.int64),
            human_paths=[np.array([pose_position(p, axes) for p in m.poses]) for _, m in paths],
            trajectory_stamps=np.array([stamp_ns(m.header.stamp) for _, m in trajectories], dtype=np.int64),
            trajectory_received=np.array([t for t, _ in trajectories], dtype=np.int64),
            trajectories=[joint_trajectory_arrays(m) for _, m in trajectories],
            joint_stamps=np.array([stamp_ns(m.header.stamp) for _, m in states], dtype=np.int64),
            joint_positions=np.array([list(m.position) for _, m in states]).reshape(-1, len(joints)),
            tasks=[m.data for _, m in by_topic["/hdb/task"]],
        )

    def latencies(self) -> np.ndarray:
        """Seconds from each pose to the trajectory answering it (poses with no trajectory left out)."""
        received = dict(zip(self.pose_stamps.tolist(), self.pose_received.tolist(), strict=True))
        pairs = [
            (r, received[s])
            for s, r in zip(self.trajectory_stamps.tolist(), self.trajectory_received.tolist(), strict=True)
            if s in received
        ]
        return np.array([(r - p) / NS for r, p in pairs])

    def missing_updates(self, period: float, window: int) -> tuple[np.ndarray, np.ndarray]:
        """Stamps of window updates (from the first answered pose on) with no path, and paths with no trajectory."""
        answered = set(self.path_stamps.tolist())
        # The first answered pose, or the first after it when the recorder missed that one.
        later = np.flatnonzero(self.pose_stamps >= self.path_stamps.min()) if answered else []
        first = int(later[0]) if len(later) else len(self.pose_stamps)
        start = max(first - window + 1, 0)  # the window that gave the first path began here
        updates = self.pose_stamps[start:][expected_updates(self.pose_stamps[start:], period, window)]
        no_path = np.array(sorted(set(updates.tolist()) - answered), dtype=np.int64)
        no_trajectory = np.array(sorted(answered - set(self.trajectory_stamps.tolist())), dtype=np.int64)
        return no_path, no_trajectory

    def invalid_trajectories(self, controller_joints: tuple[str, ...]) -> list[str]:
        """Why any recorded trajectory would have been rejected by joint_trajectory_controller on arrival."""
        problems = []
        for stamp, received, (names, times, positions, velocities) in zip(
            self.trajectory_stamps.tolist(), self.trajectory_received.tolist(), self.trajectories, strict=True
        ):
            found = check_joint_trajectory(
                names,
                times,
                positions,
                velocities,
                controller_joints=controller_joints,
                stamp=stamp / NS,
                now=received / NS,
            )
            problems += [f"trajectory stamped {stamp}: {p}" for p in found]
        return problems

    def executed(self, start_ns: int, end_ns: int) -> np.ndarray:
        """The robot's joint positions ``(K, J)`` published between two stamps."""
        inside = (self.joint_stamps >= start_ns) & (self.joint_stamps <= end_ns)
        return self.joint_positions[inside]
