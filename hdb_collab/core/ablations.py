"""``<name>_no_human`` ablations: a method with the person's movement replaced by the elapsed time alone.

They show what the person adds: each is the same method, fitted on the same demonstrations and
answering from the same robot state, but it never looks at the human states it is given, only at
how many arrived (``k`` observations at the database period ``t_D`` = ``(k - 1) t_D`` seconds).

- ``hdb_no_human``: the dual database built on elapsed time instead of the human state (every
  sample's "human" is ``[t, 1]``, its time since the demonstration started and the clock's rate),
  and recognised from the live clock. Nodes are then spans of time across all demonstrations,
  the window of the last ``n_W`` instants picks the nodes of those times, the future path follows
  the most probable transitions in time, and the robot path is the mean robot state of each.
- ``ip_no_human``: Interaction Primitives conditioned on nothing (the prior mean of the robot's
  DMP parameters), the phase the elapsed time over the mean training duration (clipped at 1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdb_collab.core.database import HierarchicalDatabase
from hdb_collab.core.demonstrations import Demonstration, checked_state
from hdb_collab.core.interaction_primitives import InteractionPrimitives
from hdb_collab.core.methods import HDBMethod, Prediction

CLOCK_AXES: tuple[str, ...] = ("t",)


def clock_states(count: int, period: float) -> np.ndarray:
    """``[t, 1]`` for ``count`` samples at ``period``: ``(count, 2)``.

    The rate is exactly 1, not a finite difference: its rounding noise would be standardised by
    its own tiny spread into a random feature.
    """
    return np.column_stack([np.arange(count) * period, np.ones(count)])


class ElapsedTimeHDB(HDBMethod):
    """HDB on the clock: the tree and the recognition see elapsed time, never the person."""

    name = "hdb_no_human"

    def fit(self, demos: Sequence[Demonstration]) -> ElapsedTimeHDB:
        clocked = [
            Demonstration(d.name, clock_states(len(d), d.period), d.robot, d.period, CLOCK_AXES, d.joint_names)
            for d in demos
        ]
        super().use(HierarchicalDatabase(self.database_config).fit(clocked))
        self.human_size = demos[0].human.shape[1]
        self._observed = 0
        return self

    def use(self, db: HierarchicalDatabase) -> ElapsedTimeHDB:
        """Refused: its database is built on elapsed time, not on the human states a model holds."""
        raise ValueError(
            "hdb_no_human builds its own database on elapsed time from the demonstrations: "
            f"fit(demos) it; a database of human states ({list(db.human_axes)}) cannot be used"
        )

    def reset(self) -> None:
        super().reset()
        self._observed = 0

    def observe(self, human_state: np.ndarray) -> None:
        self.recogniser  # noqa: B018 - refuses an unfitted method
        checked_state(human_state, self.human_size, "human state")  # unused, but refused as the others refuse it
        super().observe(np.array([self._observed * self.db.t_D, 1.0]))
        self._observed += 1

    def predict(self, robot_state: np.ndarray) -> Prediction:
        """HDB's answer without a human path (its "human" is the clock)."""
        prediction = super().predict(robot_state)
        return Prediction(robot_path=prediction.robot_path, cost=prediction.cost, info=prediction.info)


class UnconditionedIP(InteractionPrimitives):
    """IP without the person: prior mean parameters, phase from the elapsed time over the mean duration."""

    name = "ip_no_human"

    def phase(self) -> tuple[float, float]:
        if not self._observed:
            raise RuntimeError("no human state observed yet")
        now = (len(self._observed) - 1) * self.period
        return min(now / self.mean_duration, 1.0), self.mean_duration

    def condition(self, duration: float) -> np.ndarray:
        return self.mean
