import numpy as np
import pytest
import scipy.stats

from hdb_collab.core.demonstrations import Demonstration, DemonstrationError
from hdb_collab.core.interaction_primitives import InteractionPrimitives, IPConfig, IPMixture
from hdb_collab.datasets import load_tasks
from test.conftest import synthetic_demos


def observe(method, demo, count):
    method.reset()
    for state in demo.human[:count]:
        method.observe(state)


@pytest.fixture(scope="module")
def two_tasks():
    return load_tasks(["GShape:JShape", "Trapezoid:Worm"])


@pytest.mark.parametrize("stride", [1, 3])
def test_the_likelihood_is_the_dense_gaussian_density(stride):
    """``N(y; Phi mu, Phi Sigma Phi^T + W^-1)`` written out densely, on a problem small enough for it."""
    ip = InteractionPrimitives(IPConfig(n_basis=3, ridge=0.5, observation_noise=0.3)).fit(synthetic_demos(6))
    test = synthetic_demos(1, seed=5)[0]
    k, duration = 12, 1.3
    observe(ip, test, k)
    index = np.unique(np.append(np.arange(0, k, stride), k - 1))
    grid = np.linspace(0.0, 1.0, ip.config.phase_grid)
    rows = np.stack([np.interp(index * ip.period / duration, grid, column) for column in ip.responses.T], axis=1)
    q = rows.shape[1]
    phi = np.zeros((2 * len(index), ip.mean.size))
    phi[:, : 2 * q] = np.kron(np.eye(2), rows)  # both human dimensions; the robot's columns are zero
    noise = np.repeat((ip.config.observation_noise * ip.human_scale) ** 2, len(index))
    covariance = phi @ np.linalg.inv(ip.precision) @ phi.T + np.diag(noise)
    dense = scipy.stats.multivariate_normal(phi @ ip.mean, covariance).logpdf(test.human_positions[index].T.ravel())
    assert ip.log_likelihood(duration, stride) == pytest.approx(dense, rel=1e-9, abs=1e-9)


def test_with_one_task_it_is_ip(two_tasks):
    training, test = two_tasks[:6], two_tasks[6]
    ip, mixture = InteractionPrimitives().fit(training), IPMixture().fit(training)
    assert mixture.tasks == ("GShape:JShape",) and mixture.stride == ip.stride
    for k in (20, len(test) // 4, len(test) // 2):
        observe(ip, test, k)
        observe(mixture, test, k)
        expected, got = ip.predict(test.robot[k - 1]), mixture.predict(test.robot[k - 1])
        np.testing.assert_array_equal(got.robot_path.points, expected.robot_path.points)
        np.testing.assert_array_equal(got.robot_path.times, expected.robot_path.times)
        np.testing.assert_array_equal(got.human_path, expected.human_path)
        assert got.info["phase"] == expected.info["phase"]
        assert got.task == "GShape:JShape" and got.task_confidence == 1.0


def test_the_task_of_each_left_out_demo_is_recognised_from_half_its_movement(two_tasks):
    """All 14 folds; the answer is then the one of the IP fitted on the true task's demonstrations."""
    for j, test in enumerate(two_tasks):
        training = two_tasks[:j] + two_tasks[j + 1 :]
        mixture = IPMixture().fit(training)
        single = InteractionPrimitives().fit([demo for demo in training if demo.task == test.task])
        k = len(test) // 2
        observe(mixture, test, k)
        observe(single, test, k)
        prediction = mixture.predict(test.robot[k - 1])
        assert prediction.task == test.task, (test.name, prediction.info["task_log_likelihoods"])
        assert prediction.task_confidence > 0.99
        expected = single.predict(test.robot[k - 1]).robot_path.points
        np.testing.assert_allclose(prediction.robot_path.points, expected, rtol=1e-9, atol=1e-9)


def test_misuse_is_named(two_tasks):
    with pytest.raises(RuntimeError, match="not fitted"):
        IPMixture().observe(two_tasks[0].human[0])
    with pytest.raises(DemonstrationError, match="Trapezoid:Worm.*at least 2"):
        IPMixture().fit(two_tasks[:8])
    mixture = IPMixture().fit(two_tasks)
    with pytest.raises(RuntimeError, match="no human state"):
        mixture.predict(two_tasks[0].robot[0])


def test_tasks_are_scored_with_one_noise_whatever_their_spread(two_tasks):
    """Scored with each IP's own noise (a fraction of its task's spread), the task of the smaller
    spread explains an observation near the common start best; with the mixture's common noise,
    the likelihoods of one observation differ between tasks only by how well each explains it."""
    mixture = IPMixture().fit(two_tasks[1:7] + two_tasks[8:])
    pooled = np.concatenate([d.human_positions for d in two_tasks[1:7] + two_tasks[8:]]).std(axis=0)
    np.testing.assert_allclose(mixture.noise, mixture.selection_noise * pooled)
    for test in (two_tasks[0], two_tasks[7]):
        observe(mixture, test, len(test) // 10)
        assert mixture.predict(test.robot[len(test) // 10 - 1]).task == test.task
    with pytest.raises(ValueError, match="selection_noise"):
        IPMixture(selection_noise=0.0)


def test_a_person_who_never_moves_is_scored_without_a_singular_factor():
    """The person stands at (3000, 3000) in every demonstration (found by fuzzing): the human std 0 was
    floored at 1e-12, the observations weighed 1e26 against a prior precision near 1e-8, and the
    likelihood's Cholesky factor failed (LinAlgError: not positive definite)."""
    demos = [
        Demonstration.from_positions(f"d{i}", np.full((n, 2), 3000.0), np.full((n, 1), goal), 0.01, ("x", "y"), ("j1",))
        for i, (n, goal) in enumerate([(3, 7000.0), (5, 0.0), (3, 7000.0), (5, 10000.0)])
    ]
    mixture = IPMixture().fit(demos)
    observe(mixture, demos[1], 5)
    prediction = mixture.predict(demos[1].robot[4])
    assert np.all(np.isfinite(prediction.robot_path.points)) and prediction.task_confidence == 1.0
