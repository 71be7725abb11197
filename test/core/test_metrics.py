import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core.metrics import arc_length_mse, arc_length_resample, time_aligned_mse


def random_polyline(rng, dims):
    """A polyline of 2-30 vertices ``(M, dims)`` with steps of varied lengths."""
    steps = rng.normal(size=(int(rng.integers(1, 30)), dims)) * rng.uniform(0.01, 3.0, size=(1, 1))
    return np.cumsum(np.vstack([rng.normal(size=(1, dims)), steps]), axis=0)


def retimed(rng, polyline):
    """The same path sampled at other instants: extra points on its segments, some samples held (a pause)."""
    pieces = []
    for a, b in zip(polyline[:-1], polyline[1:], strict=True):
        fractions = np.sort(rng.uniform(0.0, 1.0, size=int(rng.integers(0, 4))))
        pieces.append(np.vstack([a, a + fractions[:, None] * (b - a)]))
    pieces.append(polyline[-1:])
    points = np.vstack(pieces)
    return np.repeat(points, rng.integers(1, 3, size=points.shape[0]), axis=0)


curves = {"seed": st.integers(0, 2**32 - 1), "dims": st.integers(1, 3), "n": st.integers(2, 120)}


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(**curves, shift=st.floats(-5.0, 5.0))
def test_a_curve_against_its_translate_gives_the_square_of_the_translation_either_way(seed, dims, n, shift):
    """A curve and itself moved by ``d`` have equal arc lengths at every point: the error is ``|d|^2``
    from either side (a curve against itself, ``d`` = 0, is 0), however the curve is sampled."""
    rng = np.random.default_rng(seed)
    curve = random_polyline(rng, dims)
    moved = retimed(rng, curve) + shift * rng.uniform(-1.0, 1.0, size=dims)
    d2 = float(np.sum((moved[0] - curve[0]) ** 2))
    scale = np.ptp(curve, axis=0).max() + abs(shift)
    for a, b in ((curve, moved), (moved, curve)):
        assert arc_length_mse(a, b, n) == pytest.approx(d2, rel=1e-9, abs=1e-18 * scale**2)


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(**curves)
def test_the_arc_length_mse_does_not_change_when_a_curve_is_sampled_at_other_instants(seed, dims, n):
    """Arc length ignores timing: a slow, fast or pausing execution of one path is the same path."""
    rng = np.random.default_rng(seed)
    a, b = random_polyline(rng, dims), random_polyline(rng, dims)
    slow = retimed(rng, a)
    scale = np.ptp(np.vstack([a, b]), axis=0).max()
    np.testing.assert_allclose(arc_length_resample(slow, n), arc_length_resample(a, n), rtol=0, atol=1e-9 * scale)
    assert arc_length_mse(slow, a, n) == pytest.approx(0.0, abs=1e-18 * scale**2)
    assert arc_length_mse(slow, b, n) == pytest.approx(arc_length_mse(a, b, n), rel=1e-9, abs=1e-18 * scale**2)


def test_a_shifted_copy_gives_the_square_of_the_shift():
    t = np.linspace(0, 2 * np.pi, 400)
    curve = np.stack([np.cos(t) * 5, np.sin(2 * t)], axis=1)
    shift = np.array([0.3, -0.4])
    assert arc_length_mse(curve, curve + shift) == pytest.approx(0.25, rel=1e-9)


def test_uneven_sampling_becomes_even_spacing():
    u = np.linspace(0, 1, 200) ** 3  # dense at the start
    curve = np.stack([np.cos(np.pi * u), np.sin(np.pi * u)], axis=1)
    resampled = arc_length_resample(curve, 50)
    spacing = np.linalg.norm(np.diff(resampled, axis=0), axis=1)
    np.testing.assert_allclose(spacing, spacing.mean(), rtol=1e-3)
    np.testing.assert_allclose(resampled[[0, -1]], curve[[0, -1]])


def test_repeated_points_and_a_standing_robot():
    still = np.repeat([[1.0, 2.0]], 10, axis=0)
    np.testing.assert_allclose(arc_length_resample(still, 5), np.repeat([[1.0, 2.0]], 5, axis=0))
    line = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(arc_length_resample(line, 3), [[0, 0], [1, 0], [2, 0]])


def test_time_aligned_mse_holds_the_shorter_series_at_its_end():
    a = np.array([[0.0], [1.0], [2.0]])
    b = np.array([[0.0], [1.0]])
    assert time_aligned_mse(a, b) == pytest.approx(1.0 / 3.0)


@pytest.mark.parametrize(
    ("a", "b", "n", "message"),
    [
        (np.zeros((3, 2)), np.zeros((4, 2)), 0, "n must be at least 1"),
        (np.array([[0.0, np.nan], [1.0, 1.0]]), np.zeros((4, 2)), 100, "trajectory a has NaN or infinite values"),
        (np.zeros((3, 2)), np.array([[np.inf, 0.0]]), 100, "trajectory b has NaN or infinite values"),
        (np.zeros((3, 2)), np.zeros((3, 3)), 100, "different dimensions compared: 2 and 3"),
        (np.zeros((0, 2)), np.zeros((3, 2)), 100, r"trajectory a must be \(M >= 1, d\)"),
    ],
)
def test_unusable_trajectories_are_refused_by_name(a, b, n, message):
    """Before, no points or a NaN gave a silent NaN error and other dimensions a numpy broadcast error."""
    with pytest.raises(ValueError, match=message):
        arc_length_mse(a, b, n)
    if n > 0:
        with pytest.raises(ValueError, match=message):
            time_aligned_mse(a, b)
