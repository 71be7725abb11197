import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core import DMP, DMPConfig, TimedPath, dmp, synthesise
from hdb_collab.core.dmp import basis


def smooth_curve(period=0.005, duration=2.0):
    t = np.arange(0.0, duration + 1e-9, period)
    s = t / duration
    minimum_jerk = 10 * s**3 - 15 * s**4 + 6 * s**5
    return np.stack(
        [12.0 * minimum_jerk + 2.0 * np.sin(np.pi * s) ** 2, -5.0 * np.sin(np.pi * minimum_jerk / 2)], axis=1
    )


def test_rollout_from_the_same_start_reproduces_the_curve():
    y = smooth_curve()
    dmp = DMP.fit(y, 0.005)
    out = dmp.rollout(y[0], 0.005)
    assert out.positions.shape == y.shape
    error = np.abs(out.positions - y).max(axis=0) / np.ptp(y, axis=0)
    assert error.max() < 0.01
    np.testing.assert_allclose(out.times, np.arange(len(y)) * 0.005)


def test_rollout_matches_a_fine_euler_integration_of_the_same_equations():
    y = smooth_curve(period=0.02)
    dmp = DMP.fit(y, 0.02)
    start = y[0] + np.array([1.0, -2.0])
    exact = dmp.rollout(start, 0.02)
    cfg, tau, sub = dmp.config, dmp.tau, 200
    h = 0.02 / sub
    pos, z, out = start.copy(), np.zeros(2), [start.copy()]
    for step in range((len(y) - 1) * sub):
        f = dmp.forcing(np.array([(step // sub + 0.5) * 0.02 / tau]))[0]
        dz = (cfg.alpha_z * (cfg.beta_z * (dmp.goal - pos) - z) + f) / tau
        pos, z = pos + z / tau * h, z + dz * h
        if (step + 1) % sub == 0:
            out.append(pos.copy())
    np.testing.assert_allclose(exact.positions, np.array(out), atol=2e-3 * np.ptp(y))


def test_from_a_shifted_start_it_ends_at_the_goal_at_rest():
    y = smooth_curve()
    dmp = DMP.fit(y, 0.005)
    out = dmp.rollout(y[0] + np.array([3.0, -4.0]), 0.005)
    scale = np.ptp(y, axis=0)
    assert np.all(np.abs(out.positions[-1] - dmp.goal) / scale < 0.01)
    speed_scale = scale / dmp.tau
    assert np.all(np.abs(out.velocities[-1]) / speed_scale < 0.05)


def test_rollout_from_a_phase_continues_the_movement():
    y = smooth_curve()
    dmp = DMP.fit(y, 0.005)
    full = dmp.rollout(y[0], 0.005)
    k = 150
    rest = dmp.rollout(full.positions[k], 0.005, start_velocity=full.velocities[k], start_time=k * 0.005)
    np.testing.assert_allclose(rest.positions, full.positions[k:], atol=1e-3 * np.ptp(y))


def test_synthesis_starts_at_the_current_joints_and_ends_on_the_goal_at_rest():
    path = TimedPath(times=[0.0, 0.4, 1.0], points=[[0.0, 0.0], [1.0, 0.5], [2.0, -1.0]], duration=1.2)
    current = np.array([0.3, -0.2])
    trajectory = synthesise(path, current, 0.01)
    np.testing.assert_allclose(trajectory.positions[0], current)
    np.testing.assert_allclose(trajectory.positions[-1], path.goal)
    np.testing.assert_array_equal(trajectory.velocities[-1], 0.0)
    assert np.all(np.diff(trajectory.times) > 0)
    assert np.all(np.isfinite(trajectory.positions))
    # The snap onto the goal is tiny: the rollout had already settled there.
    assert np.linalg.norm(trajectory.positions[-2] - path.goal) < 0.02


def test_synthesis_follows_the_shape_of_a_curved_path_and_ends_on_its_goal_at_rest():
    """A half circle (radius 1, from rest to rest in 2 s, 21 via points): started at the path's start, the
    trajectory is at each via point when the path is, to 1 % of the path's range per axis, as a DMP
    reproduces a smooth curve (above); a straight line to the goal would miss the top by the radius."""
    s = np.linspace(0.0, 1.0, 21)
    angle = np.pi * (10 * s**3 - 15 * s**4 + 6 * s**5)
    points = np.column_stack([np.cos(angle), np.sin(angle)])
    path = TimedPath(times=2.0 * s, points=points, duration=2.2)
    trajectory = synthesise(path, points[0], 0.01)
    at_via_times = np.column_stack([np.interp(path.times, trajectory.times, c) for c in trajectory.positions.T])
    error = np.abs(at_via_times - points).max(axis=0) / np.ptp(points, axis=0)
    assert error.max() < 0.01
    np.testing.assert_array_equal(trajectory.positions[0], points[0])
    np.testing.assert_array_equal(trajectory.positions[-1], path.goal)
    np.testing.assert_array_equal(trajectory.velocities[-1], 0.0)
    assert trajectory.duration == pytest.approx(path.duration)


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_basis=st.integers(1, 40),
    dims=st.integers(1, 3),
    magnitude=st.floats(-2.0, 4.0),
    steps=st.integers(3, 400),
)
def test_a_dmp_of_random_weights_starts_at_its_start_and_settles_on_its_goal(seed, n_basis, dims, magnitude, steps):
    """Whatever the forcing term: the rollout starts at the given position and velocity, and, the phase
    gone (6 tau: x = 1e-12), rests on the goal up to rounding of the movement's size."""
    rng = np.random.default_rng(seed)
    config = DMPConfig(n_basis=n_basis)
    weights = rng.normal(scale=10.0**magnitude, size=(n_basis, dims))
    goal, start, velocity = rng.normal(scale=5.0, size=(3, dims))
    tau = rng.uniform(0.2, 5.0)
    movement = DMP(config, weights=weights, goal=goal, tau=tau)
    period = tau / steps
    out = movement.rollout(start, period, start_velocity=velocity, end_time=6 * tau)
    np.testing.assert_array_equal(out.positions[0], start)
    np.testing.assert_allclose(out.velocities[0], velocity, rtol=1e-12, atol=1e-12)
    size = (
        np.abs(weights).max() / (config.alpha_z * config.beta_z)
        + np.abs(start - goal).max()
        + np.abs(velocity).max() * tau
    )
    np.testing.assert_allclose(out.positions[-1], goal, rtol=0, atol=1e-9 * size)
    np.testing.assert_allclose(out.velocities[-1], 0.0, atol=1e-9 * size / tau)


def test_a_single_point_path_is_a_smooth_move_to_it():
    path = TimedPath(times=[0.0], points=[[1.0, 2.0]], duration=0.5)
    trajectory = synthesise(path, np.zeros(2), 0.01)
    assert trajectory.duration == pytest.approx(0.5)
    np.testing.assert_allclose(trajectory.positions[-1], [1.0, 2.0])
    distance = np.linalg.norm(trajectory.positions - [1.0, 2.0], axis=1)
    assert np.all(np.diff(distance) <= 1e-9)


def test_synthesis_refuses_bad_input():
    path = TimedPath(times=[0.0, 1.0], points=[[0.0, 0.0], [1.0, 1.0]], duration=1.0)
    with pytest.raises(ValueError, match="current joint vector has shape"):
        synthesise(path, np.zeros(3), 0.01)
    with pytest.raises(ValueError, match="finite"):
        synthesise(path, np.array([np.nan, 0.0]), 0.01)
    with pytest.raises(ValueError, match="current joint velocity vector contains NaN"):
        synthesise(path, np.zeros(2), 0.01, current_velocity=np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"current joint velocity vector has shape \(3,\)"):
        synthesise(path, np.zeros(2), 0.01, current_velocity=np.zeros(3))
    with pytest.raises(ValueError, match="times must start at 0 and rise strictly"):
        TimedPath(times=[0.0, 0.0], points=[[0.0], [1.0]], duration=1.0)
    with pytest.raises(ValueError, match="n_basis must be at least 1, got 0"):
        DMPConfig(n_basis=0)


@pytest.mark.parametrize("field", ["alpha_z", "width", "ridge"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_dmp_setting_that_is_not_finite_is_refused(field, value):
    """Before, they were taken: synthesise returned NaN positions but for the settled last point (alpha_z,
    ridge), or the basis raised a bare 'cannot convert float NaN to integer' (width)."""
    with pytest.raises(ValueError, match="invalid DMP configuration"):
        DMPConfig(**{field: value})


@pytest.mark.parametrize("n_basis", [1, 2, 5, 30, 60])
def test_the_banded_basis_equals_the_dense_formula(n_basis):
    config = DMPConfig(n_basis=n_basis)
    s = np.linspace(-0.1, 1.2, 901)
    centres = np.linspace(0.0, 1.0, n_basis)
    sigma = config.width / max(n_basis - 1, 1)
    psi = np.exp(-0.5 * ((s[:, None] - centres[None, :]) / sigma) ** 2)
    dense = psi * (np.exp(-config.alpha_x * s) / psi.sum(axis=1))[:, None]
    np.testing.assert_allclose(basis(config, s), dense, atol=1e-13)
    weights = np.random.default_rng(n_basis).normal(size=(n_basis, 3))
    dmp = DMP(config, weights=weights, goal=np.zeros(3), tau=1.0)
    np.testing.assert_allclose(dmp.forcing(s), dense @ weights, atol=1e-12)


def test_the_grid_cache_keeps_within_its_byte_budget_and_answers_as_uncached(monkeypatch):
    """Counted in grids, 64 grids of 10 000-step paths held 300 MB; now the bytes are bounded."""
    budget = 2 * 2**20
    monkeypatch.setattr(dmp, "GRID_CACHE_BYTES", budget)
    monkeypatch.setattr(dmp, "_grids", type(dmp._grids)())
    monkeypatch.setattr(dmp, "_grid_bytes", 0)
    curve = np.column_stack([np.linspace(0, 1, 5001), np.sin(np.linspace(0, 3, 5001))])
    lengths = [*range(100, 2000, 200), 5000]  # 0.05-0.9 MB each, then 2.4 MB: more than the whole budget
    weights = {}
    for steps in lengths:
        weights[steps] = DMP.fit(curve[: steps + 1], 0.01).weights
        size = (2 * steps + 1 + DMPConfig().n_basis) * DMPConfig().n_basis * 8
        assert ((DMPConfig(), steps) in dmp._grids) == (size <= budget)  # the newest kept, if it fits at all
        assert dmp._grid_bytes == sum(g.rollout.nbytes + g.gram.nbytes for g in dmp._grids.values()) <= budget
    assert 1 < len(dmp._grids) < len(lengths)
    # The same weights as from grids built afresh, with nothing cached.
    monkeypatch.setattr(dmp, "_grids", type(dmp._grids)())
    monkeypatch.setattr(dmp, "GRID_CACHE_BYTES", 0)
    for steps in lengths:
        np.testing.assert_array_equal(DMP.fit(curve[: steps + 1], 0.01).weights, weights[steps])
