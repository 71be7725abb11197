"""Recognition: match a sliding window of human states against the tree, level by level.

The cost of a node sequence ``s = (v_1 .. v_n)`` at one level, lower is better, is
``C(s) = sum_i ||o_i - mu(v_i)|| - lambda * sum_i log P(v_i -> v_i+1)`` in standardised space;
sequences through a transition never seen are not allowed. Two solvers give identical answers:
``exhaustive`` enumerates all ``K^n`` sequences (the paper's permutation matrix), ``dp`` runs
min-sum forward and backward passes in ``O(n K^2)``.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from operator import add

import numpy as np
from scipy.sparse import csr_array

from hdb_collab.core.database import HierarchicalDatabase
from hdb_collab.core.demonstrations import checked_distance, checked_state, positions_of
from hdb_collab.core.trajectory import TimedPath

SOLVERS = ("dp", "exhaustive")


class RecognitionError(RuntimeError):
    """Recognition cannot answer (no observation yet, or no allowed sequence at the first level)."""


class SearchConfigError(ValueError):
    """A recognition configuration the model cannot run: it would fail on every window, or (a window
    longer than every demonstration, ``live.recognition.check_window``) not be calibrated."""


@dataclass(frozen=True)
class RecognitionConfig:
    """Sliding window, search and scoring; ``transition_weight`` is the paper's lambda."""

    window: int = 4
    start_level: int = 3
    cut_off: float = 2.0
    transition_weight: float = 1.0
    solver: str = "dp"
    max_sequences: int = 4_000_000

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be at least 1, got {self.window}")
        if self.start_level < 1:
            raise ValueError(f"start_level must be at least 1, got {self.start_level}")
        if not (np.isfinite(self.cut_off) and self.cut_off >= 0):
            raise ValueError(f"cut_off must be finite and non-negative, got {self.cut_off}")
        if not (np.isfinite(self.transition_weight) and self.transition_weight >= 0):
            raise ValueError(f"transition_weight must be finite and non-negative, got {self.transition_weight}")
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {list(SOLVERS)}")


def check_search(level_sizes: Sequence[int], config: RecognitionConfig) -> None:
    """Refuse an exhaustive search the tree cannot run (``SearchConfigError``): the first level searched
    considers all its ``K`` nodes, ``K^window`` sequences, in every window."""
    if config.solver != "exhaustive":
        return
    level = min(config.start_level, len(level_sizes))
    k, n = level_sizes[level - 1], config.window
    if k**n > config.max_sequences:
        # Python refuses to print an integer of more than 4300 digits (window 10 000 on 4 nodes).
        count = k**n if n * math.log10(k) < 30 else f"about 10^{n * math.log10(k):.0f}"
        raise SearchConfigError(
            f"solver exhaustive with window {n} cannot run on this model: the first level searched, {level}, "
            f"has {k} nodes, so {k}^{n} = {count} sequences, more than max_sequences={config.max_sequences}; "
            "use solver dp, a smaller window or a lower start_level"
        )


@dataclass(frozen=True, eq=False)
class LevelSolution:
    """Best sequence (indices into the considered nodes), its cost, and the nodes within the cut-off."""

    sequence: np.ndarray
    cost: float
    kept: np.ndarray  # (K,) bool


def _threshold(best: float, cut_off: float) -> float:
    """``C_best + cut_off`` with a rounding margin, so both solvers keep the same nodes."""
    return best + cut_off + 1e-9 * max(1.0, abs(best) + cut_off)


# Considered nodes up to which a level's DP runs on Python floats, where numpy's per-call overhead
# outweighs the arithmetic: the generic float path's crossover, measured on the host of 2026-12-18, is
# 6-7 nodes at window 4 and 5-6 at window 16 (two and four nodes, on scalars: 4 and 12 us a level at
# window 4, numpy's 35).
SMALL_DP_NODES = 6


def solve_dp(distances: np.ndarray, weights: np.ndarray, cut_off: float) -> LevelSolution | None:
    """Min-sum forward/backward passes: ``distances (n, K)``, ``weights (K, K)`` (inf = forbidden).

    ``alpha[i, k]`` is the best cost of a sequence ending in node k at position i, ``beta[i, k]``
    the best cost of its continuation; ``alpha + beta`` is the best cost of any sequence through
    (i, k). Up to ``SMALL_DP_NODES`` nodes on Python floats (``solve_dp_lists``), above on arrays
    (``solve_dp_arrays``): the same additions and minima, so the same answer bit for bit.
    """
    k = distances.shape[1]
    if k > SMALL_DP_NODES:
        return solve_dp_arrays(distances, weights, cut_off)
    found = solve_dp_lists(distances.tolist(), weights.ravel().tolist(), weights.T.ravel().tolist(), cut_off)
    if found is None:
        return None
    sequence, cost, kept = found
    return LevelSolution(sequence=np.array(sequence, dtype=np.int64), cost=cost, kept=np.array(kept, dtype=bool))


def solve_dp_lists(
    distances: Sequence[Sequence[float]], weights: Sequence[float], transposed: Sequence[float], cut_off: float
) -> tuple[list[int], float, list[bool]] | None:
    """``solve_dp`` on Python floats: ``distances`` n rows of K, ``weights`` the ``(K, K)`` costs
    flattened by rows (``[i * K + j]`` = ``weights[i, j]``), ``transposed`` by columns
    (``[j * K + i]``); a window of one position reads no costs (they may be empty). Returns
    ``(sequence, cost, kept)`` as lists.

    Every value is the one ``solve_dp_arrays`` computes: one IEEE addition of the same two operands,
    or an exact minimum (the inputs hold no NaN); ties go to the lowest index, as argmin's do. A step
    adds a row repeated K times to the flattened costs and takes the minimum of each run of K
    (``map(min, *[iterator] * K)``): a few C calls a step, whatever K is.
    """
    k = len(distances[0])
    if k == 2 and len(distances) > 1:
        return _solve_dp_two(distances, weights, cut_off)
    if k == 4 and len(distances) > 1:
        return _solve_dp_four(distances, weights, cut_off)
    alpha = [distances[0]]
    for row in distances[1:]:
        # [j * K + i]: alpha[-1][i] + weights[i, j]; its minimum over i, plus the distance of j.
        sums = iter(map(add, alpha[-1] * k, transposed))
        alpha.append(list(map(add, map(min, *[sums] * k) if k > 1 else sums, row)))
    last = alpha[-1]
    best = min(last)
    if not math.isfinite(best):
        return None
    node = last.index(best)
    sequence = [node]
    for previous in alpha[-2::-1]:  # the argmin of each step, recomputed along the best sequence only
        candidates = list(map(add, previous, transposed[node * k : node * k + k]))
        node = candidates.index(min(candidates))
        sequence.append(node)
    sequence.reverse()
    ahead = distances[-1]  # distances[i + 1] + beta[i + 1]
    through = [last]  # alpha[i] + beta[i]; beta[n - 1] = 0
    for i in range(len(distances) - 2, -1, -1):
        # [j * K + i']: ahead[i'] + weights[j, i']; its minimum over i' is beta[i][j].
        sums = iter(map(add, ahead * k, weights))
        beta = list(map(min, *[sums] * k) if k > 1 else sums)
        through.append(list(map(add, alpha[i], beta)))
        ahead = list(map(add, beta, distances[i]))
    threshold = _threshold(best, cut_off)
    return sequence, best, [cost <= threshold for cost in (map(min, *through) if len(through) > 1 else last)]


def _solve_dp_two(
    distances: Sequence[Sequence[float]], weights: Sequence[float], cut_off: float
) -> tuple[list[int], float, list[bool]] | None:
    """``solve_dp_lists`` for two nodes, the commonest level below the first, on scalars: the same
    additions, and ``y if y < x else x`` is the minimum of ``(x, y)`` that takes the first of equals
    (argmin's choice; equal values are the same value, the inputs holding no NaN)."""
    w00, w01, w10, w11 = weights
    a0, a1 = distances[0]
    alpha = [(a0, a1)]
    for d0, d1 in distances[1:]:
        x, y = a0 + w00, a1 + w10
        m0 = y if y < x else x
        x, y = a0 + w01, a1 + w11
        m1 = y if y < x else x
        a0, a1 = m0 + d0, m1 + d1
        alpha.append((a0, a1))
    node = 1 if a1 < a0 else 0
    best = a1 if node else a0
    if not math.isfinite(best):
        return None
    sequence = [node]
    for p0, p1 in alpha[-2::-1]:
        x, y = (p0 + w01, p1 + w11) if node else (p0 + w00, p1 + w10)
        node = 1 if y < x else 0
        sequence.append(node)
    sequence.reverse()
    e0, e1 = distances[-1]  # distances[i + 1] + beta[i + 1]
    t0, t1 = a0, a1  # the minimum over positions of alpha + beta
    for i in range(len(distances) - 2, -1, -1):
        x, y = e0 + w00, e1 + w01
        b0 = y if y < x else x
        x, y = e0 + w10, e1 + w11
        b1 = y if y < x else x
        p0, p1 = alpha[i]
        x, y = p0 + b0, p1 + b1
        if x < t0:
            t0 = x
        if y < t1:
            t1 = y
        d0, d1 = distances[i]
        e0, e1 = b0 + d0, b1 + d1
    threshold = _threshold(best, cut_off)
    return sequence, best, [t0 <= threshold, t1 <= threshold]


def _solve_dp_four(
    distances: Sequence[Sequence[float]], weights: Sequence[float], cut_off: float
) -> tuple[list[int], float, list[bool]] | None:
    """``solve_dp_lists`` for four nodes (the first level searched here, and two kept parents'
    children below it) on scalars, like ``_solve_dp_two``: each step's minimum into node j runs over
    the sources in order, ``m_j`` taking ``x_j`` only if it is smaller."""
    w00, w01, w02, w03, w10, w11, w12, w13, w20, w21, w22, w23, w30, w31, w32, w33 = weights
    a0, a1, a2, a3 = distances[0]
    alpha = [(a0, a1, a2, a3)]
    for d0, d1, d2, d3 in distances[1:]:
        m0, m1, m2, m3 = a0 + w00, a0 + w01, a0 + w02, a0 + w03
        x0, x1, x2, x3 = a1 + w10, a1 + w11, a1 + w12, a1 + w13
        m0, m1, m2, m3 = x0 if x0 < m0 else m0, x1 if x1 < m1 else m1, x2 if x2 < m2 else m2, x3 if x3 < m3 else m3
        x0, x1, x2, x3 = a2 + w20, a2 + w21, a2 + w22, a2 + w23
        m0, m1, m2, m3 = x0 if x0 < m0 else m0, x1 if x1 < m1 else m1, x2 if x2 < m2 else m2, x3 if x3 < m3 else m3
        x0, x1, x2, x3 = a3 + w30, a3 + w31, a3 + w32, a3 + w33
        m0, m1, m2, m3 = x0 if x0 < m0 else m0, x1 if x1 < m1 else m1, x2 if x2 < m2 else m2, x3 if x3 < m3 else m3
        a0, a1, a2, a3 = m0 + d0, m1 + d1, m2 + d2, m3 + d3
        alpha.append((a0, a1, a2, a3))
    last = alpha[-1]
    best = min(last)
    if not math.isfinite(best):
        return None
    node = last.index(best)
    sequence = [node]
    columns = weights[0::4], weights[1::4], weights[2::4], weights[3::4]  # weights[:, j]
    for p0, p1, p2, p3 in alpha[-2::-1]:
        v0, v1, v2, v3 = columns[node]
        candidates = p0 + v0, p1 + v1, p2 + v2, p3 + v3
        node = candidates.index(min(candidates))
        sequence.append(node)
    sequence.reverse()
    e0, e1, e2, e3 = distances[-1]  # distances[i + 1] + beta[i + 1]
    t0, t1, t2, t3 = last  # the minimum over positions of alpha + beta
    for i in range(len(distances) - 2, -1, -1):
        b0, b1, b2, b3 = e0 + w00, e0 + w10, e0 + w20, e0 + w30
        x0, x1, x2, x3 = e1 + w01, e1 + w11, e1 + w21, e1 + w31
        b0, b1, b2, b3 = x0 if x0 < b0 else b0, x1 if x1 < b1 else b1, x2 if x2 < b2 else b2, x3 if x3 < b3 else b3
        x0, x1, x2, x3 = e2 + w02, e2 + w12, e2 + w22, e2 + w32
        b0, b1, b2, b3 = x0 if x0 < b0 else b0, x1 if x1 < b1 else b1, x2 if x2 < b2 else b2, x3 if x3 < b3 else b3
        x0, x1, x2, x3 = e3 + w03, e3 + w13, e3 + w23, e3 + w33
        b0, b1, b2, b3 = x0 if x0 < b0 else b0, x1 if x1 < b1 else b1, x2 if x2 < b2 else b2, x3 if x3 < b3 else b3
        p0, p1, p2, p3 = alpha[i]
        x0, x1, x2, x3 = p0 + b0, p1 + b1, p2 + b2, p3 + b3
        t0, t1, t2, t3 = x0 if x0 < t0 else t0, x1 if x1 < t1 else t1, x2 if x2 < t2 else t2, x3 if x3 < t3 else t3
        d0, d1, d2, d3 = distances[i]
        e0, e1, e2, e3 = b0 + d0, b1 + d1, b2 + d2, b3 + d3
    threshold = _threshold(best, cut_off)
    return sequence, best, [t0 <= threshold, t1 <= threshold, t2 <= threshold, t3 <= threshold]


def solve_dp_arrays(distances: np.ndarray, weights: np.ndarray, cut_off: float) -> LevelSolution | None:
    """``solve_dp`` on arrays: ``O(n K^2)`` arithmetic in about ``4 n`` numpy calls. The backward pass
    is the forward one on the transposed costs, so both advance in one stacked step per position;
    reductions call the ufunc directly (``np.min`` goes through two Python wrappers) and the
    backtrack runs on ints.
    """
    n, k = distances.shape
    alpha, beta = np.empty((n, k)), np.empty((n, k))
    alpha[0], beta[-1] = distances[0], 0.0
    steps = np.empty((2, k, k))
    steps[0], steps[1] = weights, weights.T  # steps[1][j, i] = weights[i, j]: one step backwards
    ahead = np.empty((n, 2, k))  # ahead[i]: the distances added at step i of either pass
    ahead[:, 0], ahead[:, 1] = distances, distances[::-1]
    back = np.empty((n, k), dtype=np.intp)
    current = ahead[0]  # [alpha[i - 1], distances[n - i] + beta[n - i]]
    for i in range(1, n):
        candidates = current[:, :, None] + steps
        back[i] = candidates[0].argmin(axis=0)
        minima = _minimum(candidates, axis=1)  # [alpha[i] - distances[i], beta[n - 1 - i]]
        current = minima + ahead[i]
        alpha[i], beta[n - 1 - i] = current[0], minima[1]
    return _solution(alpha, beta, back, cut_off)


def _solution(alpha: np.ndarray, beta: np.ndarray, back: np.ndarray, cut_off: float) -> LevelSolution | None:
    """The array DPs' answer from their passes ``(n, K)``: the best sequence, backtracked along the
    argmins ``back``, its cost, and the nodes of a sequence within ``cut_off`` of it."""
    last = int(alpha[-1].argmin())
    best = float(alpha[-1, last])
    if not math.isfinite(best):
        return None
    sequence = [last]
    rows = back.tolist()
    for i in range(alpha.shape[0] - 1, 0, -1):
        sequence.append(rows[i][sequence[-1]])
    through = _minimum(alpha + beta, axis=0)
    return LevelSolution(
        sequence=np.array(sequence[::-1], dtype=np.int64), cost=best, kept=through <= _threshold(best, cut_off)
    )


_minimum = np.minimum.reduce


# Considered nodes above which the DP runs on the transitions seen alone (``solve_dp_sparse``, O(n E)
# arithmetic) instead of the dense (K, K) block (``solve_dp_arrays``, O(n K^2), and K^2 doubles, 280 MB
# at 5914 nodes, several at once while it runs): the crossover of ``bench/deep_tree.py``, the two even
# at 64 nodes on the host of 2026-12-25 (0.065 / 0.063 ms at window 4), the sparse 2.6 x faster at 128.
SPARSE_DP_NODES = 64


@dataclass(frozen=True, eq=False)
class SparseCosts:
    """Transition costs among a set of nodes as the transitions seen, grouped for either pass of the
    DP: by source (``sources`` with their ``targets`` and ``costs``, a level's rows, runs starting at
    ``source_starts``, of ``sources_leaving``), and by target then source (``forward_sources``,
    ``forward_costs``, runs of ``target_runs`` entries starting at ``target_starts``, of
    ``targets_reached``): the nodes some transition leaves, and reaches."""

    sources: np.ndarray
    targets: np.ndarray
    costs: np.ndarray
    source_starts: np.ndarray
    sources_leaving: np.ndarray
    forward_sources: np.ndarray
    forward_costs: np.ndarray
    target_starts: np.ndarray
    target_runs: np.ndarray
    targets_reached: np.ndarray

    @classmethod
    def of(cls, sources: np.ndarray, targets: np.ndarray, costs: np.ndarray) -> SparseCosts:
        """From the transitions ``sources -> targets`` ``(E,)`` of ``costs``, ordered by source then target."""
        by_target = np.lexsort((sources, targets))
        reached = targets[by_target]
        source_starts, target_starts = _run_starts(sources), _run_starts(reached)
        return cls(
            sources,
            targets,
            costs,
            source_starts,
            sources[source_starts],
            sources[by_target],
            costs[by_target],
            target_starts,
            np.diff(np.append(target_starts, reached.shape[0])),
            reached[target_starts],
        )


def _run_starts(keys: np.ndarray) -> np.ndarray:
    """Where each run of equal values of ``keys`` (grouped) starts."""
    if keys.size == 0:
        return np.empty(0, dtype=np.intp)
    return np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))


def solve_dp_sparse(distances: np.ndarray, weights: SparseCosts, cut_off: float) -> LevelSolution | None:
    """``solve_dp`` on the transitions seen alone: ``O(n E)`` arithmetic and memory in ``E``, not
    ``K^2``. Every value is ``solve_dp_arrays``' on the dense costs (``inf`` where no transition was
    seen), bit for bit: the same additions of the same operands and exact minima, ties to the lowest
    source as argmin's."""
    n, k = distances.shape
    w = weights
    alpha, beta = np.empty((n, k)), np.empty((n, k))
    alpha[0], beta[-1] = distances[0], 0.0
    back = np.zeros((n, k), dtype=np.intp)
    reached = np.empty(k)
    for i in range(1, n):
        candidates = alpha[i - 1][w.forward_sources] + w.forward_costs
        reached[:] = np.inf
        if w.target_starts.size:
            minima = np.minimum.reduceat(candidates, w.target_starts)
            reached[w.targets_reached] = minima
            first = np.where(candidates == np.repeat(minima, w.target_runs), w.forward_sources, k)
            back[i, w.targets_reached] = np.minimum.reduceat(first, w.target_starts)
        alpha[i] = reached + distances[i]
    ahead = distances[-1]  # distances[i + 1] + beta[i + 1]
    for i in range(n - 2, -1, -1):
        beta[i] = np.inf
        if w.source_starts.size:
            beta[i, w.sources_leaving] = np.minimum.reduceat(ahead[w.targets] + w.costs, w.source_starts)
        ahead = beta[i] + distances[i]
    return _solution(alpha, beta, back, cut_off)


def solve_exhaustive(
    distances: np.ndarray, weights: np.ndarray, cut_off: float, max_sequences: int = 4_000_000
) -> LevelSolution | None:
    """Score every one of the ``K^n`` sequences (the reference solver)."""
    n, k = distances.shape
    if k**n > max_sequences:
        raise ValueError(f"exhaustive search over {k}^{n} = {k**n} sequences exceeds max_sequences={max_sequences}")
    cost = distances[0].copy()
    for i in range(1, n):
        cost = cost[..., None] + weights
        cost = cost + distances[i]
    # Among equally good sequences, the one whose last node is lowest, then the one before it, and so
    # on: the dynamic programme's choice (its backtrack takes the first minimum from the end).
    backwards = cost.transpose(tuple(range(n - 1, -1, -1)))
    flat = int(np.argmin(backwards))
    best = float(backwards.flat[flat])
    if not np.isfinite(best):
        return None
    within = cost <= _threshold(best, cut_off)
    kept = np.zeros(k, dtype=bool)
    for axis in range(n):
        kept |= within.any(axis=tuple(a for a in range(n) if a != axis))
    sequence = np.array(np.unravel_index(flat, backwards.shape)[::-1], dtype=np.int64)
    return LevelSolution(sequence=sequence, cost=best, kept=kept)


@dataclass(frozen=True, eq=False)
class SearchStep:
    """What the search found at one level (1-based ``level``); node ids are that level's."""

    level: int
    considered: np.ndarray
    sequence: np.ndarray
    cost: float
    kept: np.ndarray


def transition_weights(log_p: np.ndarray, weight: float) -> np.ndarray:
    """``-lambda log P``, ``inf`` where a transition was never seen (``log P = -inf``)."""
    seen = np.isfinite(log_p)
    return np.where(seen, -weight * np.where(seen, log_p, 0.0), np.inf)


# Considered nodes up to which their transition costs are looked up pair by pair (one binary search
# each), above which row by row (the transitions seen from each node, placed among the nodes): on the
# host of 2026-12-25, pair by pair took 3.0 us for 8 nodes, 13 for 32 and 41 for 64; row by row 11.5,
# 12.3 and 13.4 us, and 65 us for 512 nodes (the dense (K, K) index before took 1.3, 4.0, 12 and 720).
PAIRWISE_NODES = 32


@dataclass(frozen=True, eq=False)
class TransitionCosts:
    """One level's transition costs ``-lambda log P`` for the transitions seen alone (``O(N)``, not
    ``(K, K)``): by rows (CSR, ``indptr``, ``successors`` ascending in a row, ``seen``), and as a step
    function of the key ``i * K + j``: ``bounds`` holds ``key, key + 1`` of each transition seen,
    ascending, and ``costs[b]`` (``b`` the number of bounds at or below a key) is that transition's
    cost for an odd b and ``inf`` for an even one, between two transitions seen. A missing transition
    is never taken for a cost of 0 (``P = 1``)."""

    size: int
    indptr: np.ndarray  # (K + 1,)
    successors: np.ndarray  # (E,)
    seen: np.ndarray  # (E,)
    bounds: np.ndarray  # (2 E,)
    costs: np.ndarray  # (2 E + 1,)

    @classmethod
    def of(cls, transitions: csr_array, weight: float) -> TransitionCosts:
        """The costs of a level's ``transitions`` (``Level.transitions``) for ``lambda = weight``."""
        k, indptr, successors = transitions.shape[0], transitions.indptr, transitions.indices
        seen = transition_weights(np.log(transitions.data), weight)
        keys = np.repeat(np.arange(k, dtype=np.int64) * k, np.diff(indptr)) + successors
        bounds = np.stack([keys, keys + 1], axis=1).ravel()
        costs = np.full(bounds.shape[0] + 1, np.inf)
        costs[1::2] = seen
        for array in (seen, bounds, costs):
            array.setflags(write=False)
        return cls(k, indptr, successors, seen, bounds, costs)

    def among(self, nodes: np.ndarray) -> np.ndarray:
        """``(n, n)`` costs between ``nodes`` (ascending ids ``(n,)``), ``inf`` where a transition was
        never seen: up to ``PAIRWISE_NODES`` nodes a binary search a pair, above them row by row."""
        n = nodes.shape[0]
        if n <= PAIRWISE_NODES:
            return self.costs[self.bounds.searchsorted(nodes[:, None] * self.size + nodes, side="right")]
        found = np.full((n, n), np.inf)
        sources, targets, costs = self._seen_among(nodes)
        found[sources, targets] = costs
        return found

    def sparse_among(self, nodes: np.ndarray) -> SparseCosts:
        """The transitions seen between ``nodes`` (ascending ids), by their positions in ``nodes``."""
        return SparseCosts.of(*self._seen_among(nodes))

    def _seen_among(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sources, targets (positions in ``nodes``) and costs of the transitions seen between
        ``nodes``, by source then target: the nodes' rows, their successors among the nodes."""
        n = nodes.shape[0]
        first = self.indptr[nodes]
        counts = self.indptr[nodes + 1] - first
        ends = np.cumsum(counts)
        entries = np.arange(ends[-1]) + np.repeat(first - ends + counts, counts)  # the nodes' rows, in turn
        successors = self.successors[entries]
        at = nodes.searchsorted(successors).clip(max=n - 1)
        into = nodes[at] == successors
        return np.repeat(np.arange(n), counts)[into], at[into], self.seen[entries[into]]


class SearchTables:
    """What the search reads from the model for one configuration, prepared once (a ``Recogniser``
    holds one): transition costs per level (``TransitionCosts``), each level's children, and the
    standardised means of every level searched stacked in one array, so one window's distances to
    all of them are a single vectorised expression instead of one per level.

    ``max_stacked`` bounds the stacked nodes: a deeper tree than that computes distances per level,
    for the considered nodes only. Small sets of considered nodes (at most ``SMALL_DP_NODES``, those
    the DP solves on Python floats) recur from window to window, and the first level searched
    considers all its nodes in every one; what the search reads for those sets is kept
    (``considered``, at most ``max_cached`` sets, then forgotten all at once), for either solver.
    """

    def __init__(
        self,
        db: HierarchicalDatabase,
        config: RecognitionConfig,
        weights: Sequence[TransitionCosts] | None = None,
        max_stacked: int = 4096,
        max_cached: int = 1024,
    ) -> None:
        self.db, self.config = db, config
        levels = db.levels
        check_search([level.size for level in levels], config)
        if weights is None:
            weights = [TransitionCosts.of(level.transitions, config.transition_weight) for level in levels]
        self.weights = tuple(weights)
        self.first = min(config.start_level, db.depth) - 1
        self.parents = tuple(level.parent for level in levels)
        self.means = tuple(level.human_mean_std for level in levels)
        sizes = [level.size for level in levels[self.first :]]
        self.offsets = tuple([0] * self.first + np.concatenate([[0], np.cumsum(sizes)[:-1]]).tolist())
        self.stacked = np.concatenate(self.means[self.first :]) if sum(sizes) <= max_stacked else None
        if self.stacked is not None:
            # The window's columns repeated once a stacked node, and the stacked means flattened: the
            # differences are then one subtraction of two (n, K d) arrays (broadcasting (n, 1, d)
            # against (1, K, d) goes d values at a time), the same values in the same (n, K, d) layout.
            self._repeated = np.tile(np.arange(self.stacked.shape[1]), self.stacked.shape[0])
            self._flat = self.stacked.ravel()
        # children[l][v]: the nodes of level l + 1 whose parent is v.
        self.children = tuple(_children(levels[i].size, self.parents[i + 1]) for i in range(db.depth - 1))
        if config.solver == "dp":
            self.solver: Callable[[np.ndarray, Considered, float], LevelSolution | None] = _dp_solver
        else:
            self.solver = functools.partial(_exhaustive_solver, max_sequences=config.max_sequences)
        self.small = SMALL_DP_NODES if config.solver == "dp" else 0
        self.max_cached = max_cached
        self._considered: dict[tuple[int, tuple[int, ...]], Considered] = {}

    def considered(self, level: int, nodes: tuple[int, ...]) -> Considered:
        """What the search reads for ``nodes`` (ids, in order) considered at 0-based ``level``."""
        key = (level, nodes)
        found = self._considered.get(key)
        if found is None:
            found = Considered.of(self, level, nodes)
            if len(nodes) <= SMALL_DP_NODES or level == self.first:  # the first level's: all its nodes, always
                if len(self._considered) >= self.max_cached:
                    self._considered.clear()
                self._considered[key] = found
        return found

    def stacked_distances(self, window: np.ndarray) -> np.ndarray:
        """``_distances(window, self.stacked)``, bit for bit: ``(n, K)`` for the window ``(n, d)``."""
        difference = (window.take(self._repeated, axis=1) - self._flat).reshape(window.shape[0], -1, window.shape[1])
        return np.sqrt(np.einsum("nkd,nkd->nk", difference, difference))


@dataclass(frozen=True, eq=False)
class Considered:
    """The nodes considered at one level, as the search reads them: their ids (read-only ``(K,)``)
    and columns in the stacked distances, their level's transition costs, and for the DP on Python
    floats (``solve_dp_lists``) the costs among them flattened by rows and by columns (empty above
    ``SMALL_DP_NODES`` nodes, where only a window of one position, which reads no costs, is solved
    on Python floats)."""

    nodes: np.ndarray
    columns: np.ndarray
    costs: TransitionCosts
    flat: list[float]
    transposed: list[float]

    @cached_property
    def weights(self) -> np.ndarray:
        """The ``(K, K)`` transition costs among the nodes, taken when first read: a window of one
        position reads none (a level's sparse costs are a binary search per pair, not an index)."""
        return self.costs.among(self.nodes)

    @cached_property
    def sparse_weights(self) -> SparseCosts:
        """The transitions seen among the nodes, for ``solve_dp_sparse`` (above ``SPARSE_DP_NODES``)."""
        return self.costs.sparse_among(self.nodes)

    @classmethod
    def of(cls, tables: SearchTables, level: int, nodes: tuple[int, ...]) -> Considered:
        ids = np.array(nodes, dtype=np.int64)
        ids.setflags(write=False)
        costs = tables.weights[level]
        columns = ids + tables.offsets[level]
        if len(nodes) > tables.small:
            return cls(ids, columns, costs, [], [])
        weights = costs.among(ids)
        return cls(ids, columns, costs, weights.ravel().tolist(), weights.T.ravel().tolist())


def _children(size: int, parents: np.ndarray) -> list[list[int]]:
    """``children[v]``: the nodes whose parent (``parents``, the level below's) is ``v``, in order."""
    children: list[list[int]] = [[] for _ in range(size)]
    for child, parent in enumerate(parents.tolist()):
        children[parent].append(child)
    return children


def _dp_solver(distances: np.ndarray, considered: Considered, cut_off: float) -> LevelSolution | None:
    """The DP on the considered nodes' dense costs, or above ``SPARSE_DP_NODES`` on the transitions seen."""
    if considered.nodes.shape[0] > SPARSE_DP_NODES:
        return solve_dp_sparse(distances, considered.sparse_weights, cut_off)
    return solve_dp(distances, considered.weights, cut_off)


def _exhaustive_solver(
    distances: np.ndarray, considered: Considered, cut_off: float, max_sequences: int
) -> LevelSolution | None:
    return solve_exhaustive(distances, considered.weights, cut_off, max_sequences)


def _distances(window: np.ndarray, means: np.ndarray) -> np.ndarray:
    """``(n, K)`` Euclidean distances of the window's states to node means ``(K, d)``."""
    difference = window[:, None, :] - means[None, :, :]
    return np.sqrt(np.einsum("nkd,nkd->nk", difference, difference))


def hierarchical_search(
    db: HierarchicalDatabase,
    window: np.ndarray,
    config: RecognitionConfig,
    weights: Sequence[TransitionCosts] | None = None,
    *,
    tables: SearchTables | None = None,
) -> list[SearchStep]:
    """Search from ``start_level`` down to the deepest level; ``window`` is standardised ``(n, d_h)``.

    ``weights[l]`` are level ``l``'s transition costs for ``config.transition_weight``; ``tables``
    (made for this ``db`` and ``config``) hold them with everything else the search reads (a
    ``Recogniser`` makes them once; computed here when not given). Returns one step per level
    searched; the last is the recognised sequence. The search stops early, keeping the deepest
    answer, if a level allows no sequence among the kept nodes' children. A level of at most
    ``SMALL_DP_NODES`` considered nodes (any level, in a window of one position) is solved on Python
    floats, the others on arrays: the DP's above ``SPARSE_DP_NODES`` on the transitions seen alone.
    """
    if tables is None:
        tables = SearchTables(db, config, weights)
    solver, cut_off, last_level, small = tables.solver, config.cut_off, db.depth - 1, tables.small
    level = tables.first
    nodes = tuple(range(tables.means[level].shape[0]))
    stacked = None if tables.stacked is None else tables.stacked_distances(window)
    if small and window.shape[0] == 1:
        small = math.inf  # one position, no transitions: Python floats are faster whatever K is
    steps: list[SearchStep] = []
    while True:
        considered = tables.considered(level, nodes)
        if stacked is None:
            distances = _distances(window, tables.means[level][considered.nodes])
        if len(nodes) <= small:
            # The considered columns picked by numpy: converting the whole stacked row to floats once
            # and picking from it costs more the wider the tree (a 14-D random walk of 300 000 states,
            # 124 stacked nodes: 0.37 against 0.34 ms an update; the same on LASA).
            picked = (distances if stacked is None else stacked[:, considered.columns]).tolist()
            found = solve_dp_lists(picked, considered.flat, considered.transposed, cut_off)
        else:
            if stacked is not None:
                distances = stacked[:, considered.columns]
            try:
                solution = solver(distances, considered, cut_off)
            except ValueError as error:  # an exhaustive search too large below the first level, on this window
                raise ValueError(f"level {level + 1} of {db.depth}, {len(nodes)} nodes considered: {error}") from None
            found = None if solution is None else (solution.sequence.tolist(), solution.cost, solution.kept.tolist())
        if found is None:
            break
        sequence, cost, kept = found
        kept_nodes = list(itertools.compress(nodes, kept))
        steps.append(
            SearchStep(
                level + 1,
                considered.nodes,
                np.array([nodes[i] for i in sequence], dtype=np.int64),
                cost,
                np.array(kept_nodes, dtype=np.int64),
            )
        )
        if level == last_level:
            break
        # The next level's nodes whose parent is kept, in order: a level's nodes are sorted by parent
        # (built so, and a model file that is not is refused), so the kept parents' children in turn are.
        children = tables.children[level]
        level += 1
        nodes = tuple(child for node in kept_nodes for child in children[node])
    return steps


def future_path(db: HierarchicalDatabase, level: int, node: int) -> np.ndarray:
    """Nodes (0-based ``level``) from ``node`` along the most probable non-self transitions.

    Never revisits a node; stops at a node where demonstrations end (its end count is at least
    its largest outgoing count) or where no unvisited successor is left.
    """
    lv = db.levels[level]
    counts = lv.transition_counts
    indptr, indices, seen, end_count = counts.indptr, counts.indices, counts.data, lv.end_count
    path, visited = [node], {node}
    # On Python scalars: a node's row holds a few successors, and numpy's calls on so few cost more than
    # the walk (3.4 against 1.2 ms a path on bench/deep_tree.py's tree of 20 levels, the first time a
    # node is reached; 0.133 against 0.049 ms on GShape:JShape's default tree; the same paths).
    while True:
        # The pairs seen from the node, by ascending successor: the first of the largest is the lowest.
        start, stop = indptr[node], indptr[node + 1]
        successors, counted = indices[start:stop].tolist(), seen[start:stop].tolist()
        outgoing = [0 if successor == node else count for successor, count in zip(successors, counted, strict=True)]
        if end_count[node] >= max(outgoing, default=0):
            break
        best, chosen = 0, -1
        for successor, count in zip(successors, outgoing, strict=True):
            if count > best and successor not in visited:
                best, chosen = count, successor
        if chosen < 0:
            break
        node = chosen
        visited.add(node)
        path.append(node)
    return np.array(path, dtype=np.int64)


def robot_path(db: HierarchicalDatabase, level: int, nodes: np.ndarray) -> TimedPath:
    """Robot means of ``nodes`` timed by node durations ``t_v = (n_v / m_v) t_D``.

    ``T_1 = 0``, ``T_i = T_{i-1} + (t_{v_{i-1}} + t_{v_i}) / 2``; the path is held at its last mean
    for half of that node's duration *(ours: the last node is occupied until then, and the hold
    lets the DMP come to rest on the goal)*.
    """
    durations = db.node_duration(level, nodes)
    times = np.concatenate([[0.0], np.cumsum((durations[:-1] + durations[1:]) / 2)])
    points = positions_of(db.levels[level].robot_mean[nodes])
    return TimedPath(times=times, points=points, duration=float(times[-1] + durations[-1] / 2))


@dataclass(frozen=True, eq=False)
class RecognitionResult:
    """The recognised sequence at ``level`` (1-based), the predicted human path and the robot path."""

    level: int
    sequence: np.ndarray
    cost: float
    steps: tuple[SearchStep, ...]
    human_path: np.ndarray  # node ids at ``level``
    human_path_states: np.ndarray  # (P, d_h) raw human means
    robot_path: TimedPath


class Recogniser:
    """Keeps the sliding window of the last ``window`` human states and recognises on demand."""

    def __init__(self, db: HierarchicalDatabase, config: RecognitionConfig | None = None) -> None:
        self.db = db
        self.config = config or RecognitionConfig()
        self._window: deque[np.ndarray] = deque(maxlen=self.config.window)
        self._paths: dict[tuple[int, int], tuple[np.ndarray, TimedPath]] = {}
        self._tables = SearchTables(db, self.config)

    def reset(self) -> None:
        """Forget the window (the person was lost, or a new movement starts)."""
        self._window.clear()

    def observe(self, state: np.ndarray) -> None:
        """Append one raw human state ``(d_h,)`` sampled on the database period."""
        state = checked_state(state, self.db.human.shape[1], "human state")
        self._window.append(checked_distance(self.db.scaler.transform(state), "human state"))

    @property
    def window(self) -> np.ndarray:
        """The standardised window ``(n, d_h)``, oldest first."""
        return np.array(self._window)

    def recognise(self) -> RecognitionResult:
        """Search the tree with the current window and predict the human and robot paths."""
        if not self._window:
            raise RecognitionError("no human state observed yet")
        steps = hierarchical_search(self.db, self.window, self.config, tables=self._tables)
        if not steps:
            raise RecognitionError(f"no allowed node sequence at level {self._tables.first + 1} for this window")
        last = steps[-1]
        level = last.level - 1
        path, timed = self._paths_from(level, int(last.sequence[-1]))
        return RecognitionResult(
            level=last.level,
            sequence=last.sequence,
            cost=last.cost,
            steps=tuple(steps),
            human_path=path,
            human_path_states=self.db.levels[level].human_mean[path],
            robot_path=timed,
        )

    def _paths_from(self, level: int, node: int) -> tuple[np.ndarray, TimedPath]:
        """Future human path and robot path from a node: fixed by the model, so computed once."""
        key = (level, node)
        if key not in self._paths:
            path = future_path(self.db, level, node)
            path.setflags(write=False)
            self._paths[key] = (path, robot_path(self.db, level, path))
        return self._paths[key]
