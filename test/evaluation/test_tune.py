"""bench/tune.py: every grid builds its method with the searched values, and the nested estimate."""

import dataclasses
import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pytest

spec = importlib.util.spec_from_file_location("tune", Path(__file__).parents[2] / "bench" / "tune.py")
tune = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tune)


def settings(method) -> dict:
    """Every field of the method's hyper-parameter dataclasses, the first holding a name winning
    (ip's own ``IPConfig`` before the ``DMPConfig`` it derives, which also has ``n_basis``)."""
    values = {}
    for value in vars(method).values():
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            for name, field in dataclasses.asdict(value).items():
                values.setdefault(name, field)
    return values


@pytest.mark.parametrize("grid", sorted(tune.GRIDS))
def test_every_configuration_of_a_grid_builds_its_method_with_those_values(grid):
    method = grid.partition("-")[0]
    names = list(tune.GRIDS[grid])
    for values in itertools.product(*tune.GRIDS[grid].values()):
        built = tune.factory(method, dict(zip(names, values, strict=True)))()
        assert built.name == method
        assert {name: settings(built)[name] for name in names} == dict(zip(names, values, strict=True))


def test_the_nested_estimate_scores_each_pair_by_the_choice_made_on_the_others():
    # configuration 0 is best on pairs 0 and 1, configuration 1 on pair 2
    scores = np.array([[1.0, 1.0, 9.0], [2.0, 2.0, 0.0]])
    nested, chosen = tune.nested_estimate(scores)
    # pair 0: others (1, 2) favour 1 (2.0 vs 5.0) -> 2.0; pair 1 likewise -> 2.0; pair 2: others favour 0 -> 9.0
    assert chosen == [1, 1, 0]
    assert nested == pytest.approx((2.0 + 2.0 + 9.0) / 3)
