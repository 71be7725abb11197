"""Evidence for issue 9: how well can the handover point be told from half of the hand's reach?

The handover target asks for the robot's tool within 3 cm of the true handover point, with half
of the hand movement observed, in 90 % of the left-out demonstrations. Whatever a method does, it
must first know where the hand is going; this measures how well that can be estimated from the
same observation (the hand's tracked positions up to ``hand_start + (hand_arrival - hand_start)
/ 2``, the instant ``hdb_collab.evaluation.goals`` scores), per family:

- ``many_reaches``: regressors trained on fresh reaches of the family drawn by the generator
  itself (``draw_reach``, another seed) and told when the hand started moving, which no method
  is: the observed positions at ``ONSET_POINTS`` times from the onset to now and the time since
  the onset. Ridge linear maps trained on 23 (a family's demonstrations less one) up to
  ``--train`` reaches show how the estimate improves with data; a multi-layer perceptron
  (scikit-learn) on all of them comes near the best any estimator can do from this observation.
  Each is scored on the data set's own demonstrations and on ``--test`` fresh reaches.
- ``demonstrations``: what the data set's own 23 other demonstrations teach, leave one out: a
  ridge map from the positions at ``n`` times from the detected onset (the hand 1 cm from its
  rest) and the time since, the best of a small grid of ``n`` and ridge chosen on these very folds
  (optimistic).

Only the hand's end point is estimated; a method must still bring the tool there, so these are
ceilings for the target, not figures of a method. Writes ``bench/results/goal_ceiling.json``.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np
from output import RESULTS, write_json
from sklearn.neural_network import MLPRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from hdb_collab.datasets.handover import HandoverConfig, draw_reach, generated, hand_positions
from hdb_collab.evaluation.goals import TOLERANCE, half_way

ONSET_POINTS = 12
ONSET_DISTANCE = 0.01  # metres from the rest position at which the detected onset is
TRAIN_SIZES = (23, 100, 500, 2000)  # how the linear map improves with the number of reaches
LINEAR_RIDGE = 1e-3
GRID = {"points": (3, 4, 6), "ridge": (1e-3, 1e-2, 1e-1)}


def features(observed: np.ndarray, onset: int, period: float, points: int) -> np.ndarray:
    """Positions ``(k + 1, 3)`` at ``points`` times from ``onset`` to the last, and the time since the onset."""
    index = np.linspace(onset, observed.shape[0] - 1, points).round().astype(int)
    return np.append(observed[index].ravel(), (observed.shape[0] - 1 - onset) * period)


def fresh_reaches(config: HandoverConfig, family, count: int, rng: np.random.Generator):
    """Features (onset given) and handover points of ``count`` new reaches, noisy up to half way."""
    x, y = [], []
    for _ in range(count):
        reach = draw_reach(config, family, rng)
        now = int(round((reach["pre_rest"] + 0.5 * reach["duration"]) / config.period))
        times = np.arange(now + 1) * config.period
        observed = hand_positions(reach, times) + rng.normal(scale=config.tracker_noise, size=(now + 1, 3))
        x.append(features(observed, int(round(reach["pre_rest"] / config.period)), config.period, ONSET_POINTS))
        y.append(reach["point"])
    return np.array(x), np.array(y)


def observed_half(demo) -> np.ndarray:
    """A data-set demonstration's tracked hand positions up to half of its reach."""
    return demo.demonstration.human_positions[: half_way(demo, demo.demonstration.period) + 1]


def scores(predicted: np.ndarray, truth: np.ndarray) -> dict:
    errors = np.linalg.norm(predicted - truth, axis=1)
    return {
        "median_cm": float(100 * np.median(errors)),
        "p90_cm": float(100 * np.quantile(errors, 0.9)),
        "within_3cm_percent": float(100 * np.mean(errors <= TOLERANCE)),
        "count": int(errors.size),
    }


def ridge_map(x: np.ndarray, y: np.ndarray, ridge: float):
    """A linear map from standardised features ``x (n, k)`` to ``y (n, 3)``, shrunk by ``ridge``."""
    mean, std, target = x.mean(axis=0), x.std(axis=0) + 1e-12, y.mean(axis=0)
    a = (x - mean) / std
    weights = np.linalg.solve(a.T @ a + ridge * len(a) * np.eye(a.shape[1]), a.T @ (y - target))
    return lambda new: target + ((new - mean) / std) @ weights


def many_reaches(config: HandoverConfig, family, demos, train: int, test: int, seed: int) -> dict:
    """Linear maps trained on more and more fresh reaches, and the perceptron on all of them."""
    rng = np.random.default_rng(seed)
    x_train, y_train = fresh_reaches(config, family, train, rng)
    x_test, y_test = fresh_reaches(config, family, test, rng)
    period = config.period
    x_demos = np.array(
        [features(observed_half(d), int(round(d.hand_start / period)), period, ONSET_POINTS) for d in demos]
    )
    y_demos = np.array([d.handover_point for d in demos])
    predictors = {
        f"linear, {n} reaches": ridge_map(x_train[:n], y_train[:n], LINEAR_RIDGE) for n in TRAIN_SIZES if n < train
    }
    predictors[f"linear, {train} reaches"] = ridge_map(x_train, y_train, LINEAR_RIDGE)
    predictors[f"perceptron, {train} reaches"] = (
        make_pipeline(
            StandardScaler(),
            MLPRegressor(hidden_layer_sizes=(128, 128), max_iter=300, early_stopping=True, random_state=seed),
        )
        .fit(x_train, y_train)
        .predict
    )
    return {
        name: {"data_set": scores(predict(x_demos), y_demos), "fresh": scores(predict(x_test), y_test)}
        for name, predict in predictors.items()
    }


def detected_onset(observed: np.ndarray) -> int:
    moved = np.linalg.norm(observed - observed[:5].mean(axis=0), axis=1) > ONSET_DISTANCE
    return int(np.argmax(moved))


def demonstrations(demos, period: float) -> dict:
    """Leave-one-out ridge maps over the family's other demonstrations; every grid point and the best."""
    truth = np.array([d.handover_point for d in demos])
    observed = [observed_half(d) for d in demos]
    onsets = [detected_onset(o) for o in observed]
    grid = {}
    for points, ridge in itertools.product(GRID["points"], GRID["ridge"]):
        x = np.array([features(o, onset, period, points) for o, onset in zip(observed, onsets, strict=True)])
        predicted = np.empty_like(truth)
        for i in range(len(demos)):
            train = np.arange(len(demos)) != i
            predicted[i] = ridge_map(x[train], truth[train], ridge)(x[i])
        grid[f"points={points} ridge={ridge:g}"] = scores(predicted, truth)
    best = max(grid, key=lambda key: (grid[key]["within_3cm_percent"], -grid[key]["median_cm"]))
    return {"best": best, **grid[best], "grid": grid}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=20000, help="fresh reaches per family to train on")
    parser.add_argument("--test", type=int, default=2000, help="fresh reaches per family to score on")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS / "goal_ceiling.json")
    args = parser.parse_args(argv)
    config = HandoverConfig()
    results: dict = {"observed": "half of the hand movement", "tolerance_m": TOLERANCE, "families": {}}
    for family in config.families:
        demos = [d for d in generated() if d.family == family.name]
        figures = {
            "many_reaches": many_reaches(config, family, demos, args.train, args.test, args.seed),
            "demonstrations": demonstrations(demos, config.period),
        }
        results["families"][family.name] = figures
        for name, got in figures["many_reaches"].items():
            told = {
                where: f"{got[where]['median_cm']:.1f} cm, {got[where]['within_3cm_percent']:.0f} %" for where in got
            }
            print(f"{family.name}: {name}, onset given (median, within 3 cm): {told}", flush=True)
        best = figures["demonstrations"]
        print(
            f"{family.name}: ridge on the other demonstrations ({best['best']}): {best['median_cm']:.1f} cm median,"
            f" {best['within_3cm_percent']:.0f} % within 3 cm",
            flush=True,
        )
    write_json(args.out, results)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
