"""The dual hierarchical database: a k-means binary tree over all human states of all demos.

Every level partitions all samples (leaves are copied down), carries a transition graph between
its nodes, and mirrors each node in the robot part (the mean robot state of its samples).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import csr_array
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits

from hdb_collab.core.demonstrations import Demonstration, check_consistent


@dataclass(frozen=True)
class DatabaseConfig:
    """When to stop splitting; ``seed`` makes every build of the same demos identical.

    The defaults were chosen by LOOCV on the ten default LASA pairs (docs/EVALUATION.md, "Hyper-parameters").
    """

    min_node_size: int = 200
    variability_threshold: float = 0.15
    max_levels: int = 7
    seed: int = 0
    kmeans_restarts: int = 3

    def __post_init__(self) -> None:
        # Whole numbers as ints (a numpy integer is taken as one): a float passed fit and save and was
        # then refused by load, a numpy integer failed save's JSON.
        for name in ("min_node_size", "max_levels", "seed", "kmeans_restarts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if isinstance(self.variability_threshold, bool) or not isinstance(
            self.variability_threshold, (int, float, np.integer, np.floating)
        ):
            raise ValueError(f"variability_threshold must be a number, got {self.variability_threshold!r}")
        object.__setattr__(self, "variability_threshold", float(self.variability_threshold))
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be in [0, 2**32), as k-means takes it, got {self.seed}")
        if self.min_node_size < 2:
            raise ValueError(f"min_node_size must be at least 2, got {self.min_node_size}")
        if not 0.0 <= self.variability_threshold < 1.0:
            raise ValueError(f"variability_threshold must be in [0, 1), got {self.variability_threshold}")
        if self.max_levels < 1:
            raise ValueError(f"max_levels must be at least 1, got {self.max_levels}")
        if self.kmeans_restarts < 1:
            raise ValueError(f"kmeans_restarts must be at least 1, got {self.kmeans_restarts}")


STILL = 1e-9  # a column whose std is at most this times 1 + |its mean| does not move


def constant_columns(states: np.ndarray) -> np.ndarray:
    """Which columns of ``states`` ``(N, d)`` never change, ``(d,)`` bool: up to rounding, as a still
    column's std is 0 or rounding noise (1e-17 for a plane's height that a frame transform left one
    ulp apart, and its velocities' likewise), not only when every value is the same."""
    return states.std(axis=0) <= STILL * (1.0 + np.abs(states.mean(axis=0)))


@dataclass(frozen=True)
class Scaler:
    """Per-dimension standardisation of human states: ``(x - mean) / scale``.

    A dimension constant over all samples keeps its raw units (scale 1): its std is rounding noise
    (about 1e-15 of its value, not 0), and dividing by it would make a live state a micron (or, one
    ulp apart, a nanometre) off that value millions of standard deviations away from every node.
    """

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, states: np.ndarray) -> Scaler:
        scale = states.std(axis=0)
        constant = constant_columns(states)
        return cls(mean=states.mean(axis=0), scale=np.where(constant, 1.0, scale))

    def transform(self, states: np.ndarray) -> np.ndarray:
        return (np.asarray(states, dtype=float) - self.mean) / self.scale


@dataclass(frozen=True, eq=False)
class Level:
    """One level of the tree: ``K`` nodes partitioning all ``N`` samples.

    ``parent[k]`` is node k's parent at the level above (-1 at the root); ``transitions`` rows sum
    to 1 (a node no demonstration leaves is absorbing); ``passes`` is ``m_v``, ``count`` is ``n_v``.
    The transition graphs are sparse, the transitions seen alone (at most ``N`` entries): dense
    ``(K, K)`` arrays took 5.9 GB building a tree of 7000 samples split down to single ones.
    """

    labels: np.ndarray  # (N,) node of every sample
    parent: np.ndarray  # (K,)
    is_leaf: np.ndarray  # (K,) the node is copied unchanged to the next level
    count: np.ndarray  # (K,) n_v
    passes: np.ndarray  # (K,) m_v
    human_mean: np.ndarray  # (K, d_h) raw units
    human_mean_std: np.ndarray  # (K, d_h) standardised
    robot_mean: np.ndarray  # (K, d_r)
    transition_counts: csr_array  # (K, K) consecutive sample pairs within demonstrations, the pairs seen
    transitions: csr_array  # (K, K) row-normalised: the transitions seen, and an absorbing node's to itself
    start_count: np.ndarray  # (K,) demonstrations starting in the node
    end_count: np.ndarray  # (K,) demonstrations ending in the node

    @property
    def size(self) -> int:
        return self.parent.shape[0]


def _summarise_level(
    labels: np.ndarray,
    parent: np.ndarray,
    is_leaf: np.ndarray,
    human: np.ndarray,
    human_std: np.ndarray,
    robot: np.ndarray,
    offsets: np.ndarray,
) -> Level:
    """Everything a level knows, derived from the sample labels alone (vectorised)."""
    k = parent.shape[0]
    count = np.bincount(labels, minlength=k)
    if np.any(count == 0):
        raise ValueError(f"empty node(s) {np.flatnonzero(count == 0).tolist()} in a level")

    def means(states: np.ndarray) -> np.ndarray:
        sums = np.stack([np.bincount(labels, weights=col, minlength=k) for col in states.T], axis=1)
        return sums / count[:, None]

    first = np.zeros(labels.shape[0], dtype=bool)
    first[offsets[:-1]] = True
    last = np.zeros(labels.shape[0], dtype=bool)
    last[offsets[1:] - 1] = True
    pass_start = first.copy()
    pass_start[1:] |= labels[1:] != labels[:-1]
    passes = np.bincount(labels[pass_start], minlength=k)

    within = ~last[:-1]  # pair (s, s+1) lies inside one demonstration
    source = labels[:-1][within]
    pair, pair_count = np.unique(source * k + labels[1:][within], return_counts=True)  # keys i * K + j
    row = np.bincount(source, minlength=k)
    absorbing = np.flatnonzero(row == 0) * (k + 1)  # (v, v) of a node no pair leaves
    keys = np.concatenate([pair, absorbing])
    order = np.argsort(keys)
    probabilities = np.concatenate([pair_count / row[pair // k], np.ones(absorbing.shape[0])])

    return Level(
        labels=labels,
        parent=parent,
        is_leaf=is_leaf,
        count=count,
        passes=passes,
        human_mean=means(human),
        human_mean_std=means(human_std),
        robot_mean=means(robot),
        transition_counts=_sparse(pair, pair_count, k),
        transitions=_sparse(keys[order], probabilities[order], k),
        start_count=np.bincount(labels[first], minlength=k),
        end_count=np.bincount(labels[last], minlength=k),
    )


def _sparse(keys: np.ndarray, values: np.ndarray, k: int) -> csr_array:
    """The read-only ``(k, k)`` array holding ``values`` at the ascending keys ``i * k + j`` (CSR: row i's
    entries lie between its first key at or above ``i * k`` and the next row's)."""
    matrix = csr_array((values, keys % k, np.searchsorted(keys, np.arange(k + 1) * k)), shape=(k, k))
    for array in (matrix.data, matrix.indices, matrix.indptr):
        array.setflags(write=False)
    return matrix


def _freeze(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


class NotFittedError(RuntimeError):
    """The database was used before ``fit`` or ``load``."""


_NOT_FITTED = "the database is empty: call fit(demos) or HierarchicalDatabase.load(path)"
# What fit or load installs (``_set_state``): reading one before is refused by name, not by a bare AttributeError.
_STATE = frozenset(
    ("human", "robot", "offsets", "demo_names", "demo_tasks", "period", "human_axes", "joint_names", "scaler")
    + ("sources", "human_frame")
)


class HierarchicalDatabase:
    """The HDB of Deniša, Nemec and Ude (ICAR 2017); build with ``fit``, restore with ``load``."""

    def __init__(self, config: DatabaseConfig | None = None) -> None:
        self.config = config or DatabaseConfig()
        self._levels: tuple[Level, ...] | None = None

    def __getattr__(self, name: str) -> object:
        """Only called for an attribute not set: the model's state before ``fit`` or ``load``."""
        if name in _STATE:
            raise NotFittedError(f"{_NOT_FITTED} (reading {name!r})")
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # --- building -----------------------------------------------------------------------------

    def fit(
        self,
        demos: Sequence[Demonstration],
        sources: Mapping[str, str] | None = None,
        progress: Callable[[int, int], None] | None = None,
        human_frame: str = "",
    ) -> HierarchicalDatabase:
        """Build the tree from ``demos``; ``sources`` (file -> SHA-256) is kept for the model file.

        ``progress(level, max_levels)`` is called after each level is built. ``human_frame`` is the
        frame_id the human positions are expressed in ("" when unknown); live poses in another frame
        are refused.
        """
        check_consistent(demos)
        lengths = np.array([len(d) for d in demos])
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        human = np.concatenate([d.human for d in demos])
        robot = np.concatenate([d.robot for d in demos])
        scaler = Scaler.fit(human)
        labels_per_level, parents, leaves = self._grow(scaler.transform(human), progress)
        self._set_state(
            human=human,
            robot=robot,
            offsets=offsets,
            demo_names=tuple(d.name for d in demos),
            demo_tasks=tuple(d.task for d in demos),
            period=float(demos[0].period),
            human_axes=demos[0].human_axes,
            joint_names=demos[0].joint_names,
            scaler=scaler,
            labels_per_level=labels_per_level,
            parents=parents,
            leaves=leaves,
            sources=dict(sources or {}),
            human_frame=str(human_frame),
        )
        return self

    def _grow(
        self, z: np.ndarray, progress: Callable[[int, int], None] | None
    ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Split level by level until every node is a leaf or ``max_levels`` is reached."""
        cfg = self.config
        root_variability = _variability(z)
        labels = np.zeros(z.shape[0], dtype=np.int64)
        labels_per_level, parents, leaves = [labels], [np.array([-1])], []
        for level_number in range(1, cfg.max_levels + 1):
            order = np.argsort(labels, kind="stable")
            bounds = np.searchsorted(labels[order], np.arange(parents[-1].shape[0] + 1))
            members = [order[bounds[j] : bounds[j + 1]] for j in range(bounds.shape[0] - 1)]
            is_leaf = np.array(
                [
                    level_number == cfg.max_levels
                    or m.shape[0] < cfg.min_node_size
                    or _variability(z[m]) < cfg.variability_threshold * root_variability
                    for m in members
                ]
            )
            split = {j: self._split(z[m]) for j, m in enumerate(members) if not is_leaf[j]}
            for j, halves in split.items():
                if halves is None:
                    is_leaf[j] = True
            leaves.append(is_leaf)
            if progress is not None:
                progress(level_number, cfg.max_levels)
            if is_leaf.all():
                break
            new_labels = np.empty_like(labels)
            new_parent = []
            for j, m in enumerate(members):
                halves = split.get(j)
                if halves is None:
                    new_labels[m] = len(new_parent)
                    new_parent.append(j)
                else:
                    new_labels[m] = len(new_parent) + halves
                    new_parent.extend([j, j])
            labels = new_labels
            labels_per_level.append(labels)
            parents.append(np.array(new_parent))
        return labels_per_level, parents, leaves

    def _split(self, z: np.ndarray) -> np.ndarray | None:
        """2-means labels (0/1) of one node's samples, or None when it cannot be split in two."""
        if not (z != z[0]).any():  # fewer than two distinct states (O(N); np.unique sorts the rows)
            return None
        # One thread: scikit-learn's OpenMP pool costs far more than it saves on a node of a few
        # thousand samples, and on a loaded machine it made builds 40 times slower.
        with warnings.catch_warnings(), threadpool_limits(1):
            warnings.simplefilter("ignore")
            halves = KMeans(
                n_clusters=2, n_init=self.config.kmeans_restarts, random_state=self.config.seed
            ).fit_predict(z)
        if halves.min() == halves.max():
            return None
        return halves.astype(np.int64)

    def _set_state(
        self,
        *,
        human: np.ndarray,
        robot: np.ndarray,
        offsets: np.ndarray,
        demo_names: tuple[str, ...],
        demo_tasks: tuple[str, ...],
        period: float,
        human_axes: tuple[str, ...],
        joint_names: tuple[str, ...],
        scaler: Scaler,
        labels_per_level: Sequence[np.ndarray],
        parents: Sequence[np.ndarray],
        leaves: Sequence[np.ndarray],
        sources: dict[str, str],
        human_frame: str = "",
    ) -> None:
        """Install a built or loaded tree; every derived quantity is recomputed from the labels."""
        human, robot, offsets = _freeze(human), _freeze(robot), _freeze(offsets)
        human_std = scaler.transform(human)
        self.human, self.robot, self.offsets = human, robot, offsets
        self.demo_names, self.demo_tasks, self.period = demo_names, demo_tasks, period
        self.human_axes, self.joint_names = tuple(human_axes), tuple(joint_names)
        self.scaler = Scaler(_freeze(scaler.mean), _freeze(scaler.scale))
        self.sources = sources
        self.human_frame = human_frame
        self._levels = tuple(
            _summarise_level(labels, parent, leaf, human, human_std, robot, offsets)
            for labels, parent, leaf in zip(labels_per_level, parents, leaves, strict=True)
        )
        for level in self._levels:
            for value in vars(level).values():
                if isinstance(value, np.ndarray):
                    value.setflags(write=False)

    # --- reading ------------------------------------------------------------------------------

    @property
    def levels(self) -> tuple[Level, ...]:
        """Level 1 (the root) is ``levels[0]``."""
        if self._levels is None:
            raise NotFittedError(_NOT_FITTED)
        return self._levels

    @property
    def depth(self) -> int:
        return len(self.levels)

    @property
    def t_D(self) -> float:  # noqa: N802 - the paper's name
        """The database sample period in seconds."""
        self.levels  # noqa: B018 - raises when not fitted
        return self.period

    @property
    def n_samples(self) -> int:
        return self.human.shape[0]

    @property
    def n_demos(self) -> int:
        return self.offsets.shape[0] - 1

    def demonstrations(self) -> list[Demonstration]:
        """The training demonstrations, as stored in the model (any method can be fitted on them)."""
        return [
            Demonstration(
                name=name,
                human=self.human[start:stop],
                robot=self.robot[start:stop],
                period=self.period,
                human_axes=self.human_axes,
                joint_names=self.joint_names,
                task=task,
            )
            for name, task, start, stop in zip(
                self.demo_names, self.demo_tasks, self.offsets[:-1], self.offsets[1:], strict=True
            )
        ]

    @property
    def tasks(self) -> tuple[str, ...]:
        """The distinct task labels, in order of first appearance."""
        return tuple(dict.fromkeys(self.demo_tasks))

    def demo_of_sample(self) -> np.ndarray:
        """``(N,)`` index of the demonstration each stacked sample came from."""
        return np.repeat(np.arange(self.n_demos), np.diff(self.offsets))

    def node_duration(self, level: int, nodes: np.ndarray) -> np.ndarray:
        """``t_v = (n_v / m_v) * t_D`` of ``nodes`` at 0-based ``level``: how long a pass lasts."""
        lv = self.levels[level]
        return lv.count[nodes] / lv.passes[nodes] * self.period

    def parameters(self) -> dict:
        return asdict(self.config)

    # --- the model file -----------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the model atomically to ``path`` (see ``model_file``)."""
        from hdb_collab.core import model_file

        return model_file.save(self, path)

    @classmethod
    def load(cls, path: str | Path) -> HierarchicalDatabase:
        """Read a model written by ``save``; raises ``ModelFileError`` saying what is wrong (and is
        stopped as ``model_file.load`` says)."""
        from hdb_collab.core import model_file

        return model_file.load(path)


def _variability(z: np.ndarray) -> float:
    """RMS distance of samples to their mean (standardised space)."""
    return float(np.sqrt(np.mean(np.sum((z - z.mean(axis=0)) ** 2, axis=1))))
