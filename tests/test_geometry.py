"""Property tests of ccslam.geometry: SE(2) group axioms, transforms, wrapping, models."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from _mapfactory import random_covs
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import ArrayLike

from ccslam import geometry as g
from ccslam.arrays import FloatArray

# no deadline: timing belongs in benchmarks, not in tests
prop = settings(deadline=None, max_examples=200)

TOL = 1e-9

coord = st.floats(-1e3, 1e3, allow_nan=False)
heading = st.floats(-np.pi, np.pi, allow_nan=False)
any_angle = st.floats(-1e4, 1e4, allow_nan=False)
# headings a few turns either way: a heading of 1e4 rad is only known to ~1e-12 rad
poses = st.tuples(coord, coord, st.floats(-20.0, 20.0)).map(np.array)
points = st.tuples(coord, coord).map(np.array)


def angle_diff(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Smallest absolute angle between a and b (robust at the +-pi seam)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return np.abs(np.arctan2(np.sin(d), np.cos(d)))


def scale_of(*arrays: ArrayLike) -> float:
    """1 + the largest coordinate involved: absolute errors grow with it."""
    return 1.0 + max(float(np.max(np.abs(np.asarray(x)))) for x in arrays)


def assert_pose_close(a: np.ndarray, b: np.ndarray, scale: float, tol: float = TOL) -> None:
    np.testing.assert_allclose(a[..., :2], b[..., :2], atol=tol * scale, rtol=0)
    assert np.all(angle_diff(a[..., 2], b[..., 2]) <= tol)


def in_range(a: np.ndarray) -> bool:
    return bool(np.all((a > -np.pi) & (a <= np.pi)))


# --- wrap_angle ------------------------------------------------------------------


@prop
@given(st.floats(-1e12, 1e12, allow_nan=False))
def test_wrap_angle_range(a: float) -> None:
    assert in_range(g.wrap_angle(a))


@prop
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_idempotent_exactly(a: float) -> None:
    w = g.wrap_angle(a)
    assert g.wrap_angle(w) == w


@prop
@given(heading.filter(lambda a: a > -np.pi))
def test_wrap_angle_leaves_wrapped_angles_unchanged(a: float) -> None:
    assert g.wrap_angle(a) == a


@prop
@given(st.floats(-1e3, 1e3, allow_nan=False), st.integers(-50, 50))
def test_wrap_angle_2pi_periodic(a: float, k: int) -> None:
    shifted = g.wrap_angle(a + 2.0 * np.pi * k)
    assert in_range(shifted)
    # a + 2 pi k rounds: allow a few ulps of the shifted value
    assert angle_diff(shifted, g.wrap_angle(a)) <= 1e-12 * (1.0 + abs(a) + 7.0 * abs(k))


@prop
@given(any_angle)
def test_wrap_angle_same_direction(a: float) -> None:
    w = g.wrap_angle(a)
    assert abs(np.cos(w) - np.cos(a)) <= 1e-9
    assert abs(np.sin(w) - np.sin(a)) <= 1e-9


def test_wrap_angle_seam() -> None:
    assert g.wrap_angle(np.pi) == np.pi
    assert g.wrap_angle(-np.pi) == np.pi
    assert g.wrap_angle(3.0 * np.pi) == pytest.approx(np.pi)
    # just above pi: must not come out as -pi
    above = np.nextafter(np.pi, 4.0)
    assert in_range(g.wrap_angle(above))
    np.testing.assert_array_equal(
        g.wrap_angle(np.array([[0.0, np.pi], [-np.pi, 2 * np.pi]])).shape, (2, 2)
    )


# --- group axioms ------------------------------------------------------------------


@prop
@given(poses, poses, poses)
def test_compose_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    assert_pose_close(
        g.compose(g.compose(a, b), c), g.compose(a, g.compose(b, c)), scale_of(a, b, c)
    )


@prop
@given(poses)
def test_identity(a: np.ndarray) -> None:
    e = np.zeros(3)
    wrapped = np.array([a[0], a[1], g.wrap_angle(a[2])])
    np.testing.assert_array_equal(g.compose(a, e), wrapped)
    assert_pose_close(g.compose(e, a), wrapped, scale_of(a))


@prop
@given(poses)
def test_inverse(a: np.ndarray) -> None:
    e = np.zeros(3)
    assert_pose_close(g.compose(a, g.inverse(a)), e, scale_of(a))
    assert_pose_close(g.compose(g.inverse(a), a), e, scale_of(a))
    assert_pose_close(g.inverse(g.inverse(a)), a, scale_of(a))


@prop
@given(poses, poses)
def test_inverse_of_product(a: np.ndarray, b: np.ndarray) -> None:
    assert_pose_close(
        g.inverse(g.compose(a, b)), g.compose(g.inverse(b), g.inverse(a)), scale_of(a, b)
    )


@prop
@given(poses, poses)
def test_between(a: np.ndarray, b: np.ndarray) -> None:
    ab = g.between(a, b)
    assert_pose_close(g.compose(a, ab), b, scale_of(a, b))
    assert_pose_close(g.between(b, a), g.inverse(ab), scale_of(a, b))
    assert in_range(ab[2])


@prop
@given(poses, poses)
def test_compose_wraps_heading(a: np.ndarray, b: np.ndarray) -> None:
    assert in_range(g.compose(a, b)[2])
    assert in_range(g.inverse(a)[2])


# --- transforms of points -------------------------------------------------------------


@prop
@given(poses, points)
def test_transform_round_trip(a: np.ndarray, p: np.ndarray) -> None:
    scale = 1.0 + np.max(np.abs(a[:2])) + np.max(np.abs(p))
    np.testing.assert_allclose(g.transform_to(a, g.transform_from(a, p)), p, atol=TOL * scale)
    np.testing.assert_allclose(g.transform_from(a, g.transform_to(a, p)), p, atol=TOL * scale)


@prop
@given(poses, points)
def test_transform_from_matches_spec_formula(a: np.ndarray, p: np.ndarray) -> None:
    # formats.md: p_global = R(theta) @ p_r + [dx, dy]
    expected = g.rotation(a[2]) @ p + a[:2]
    np.testing.assert_allclose(g.transform_from(a, p), expected, atol=1e-9, rtol=1e-12)


@prop
@given(poses, poses, points)
def test_transform_consistent_with_compose(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> None:
    scale = 1.0 + np.max(np.abs(np.concatenate([a[:2], b[:2], p])))
    one_step = g.transform_from(g.compose(a, b), p)
    two_steps = g.transform_from(a, g.transform_from(b, p))
    np.testing.assert_allclose(one_step, two_steps, atol=TOL * scale)
    np.testing.assert_allclose(
        g.transform_to(a, p), g.transform_from(g.inverse(a), p), atol=TOL * scale
    )


@prop
@given(poses, poses)
def test_pose_transform_matches_spec(a: np.ndarray, q: np.ndarray) -> None:
    # formats.md: a pose (x, y, h) maps to (R p + d, h + theta)
    moved = g.compose(a, q)
    np.testing.assert_allclose(moved[:2], g.transform_from(a, q[:2]), atol=1e-9, rtol=1e-12)
    assert angle_diff(moved[2], a[2] + q[2]) <= TOL


# --- sensor model -------------------------------------------------------------------


@prop
@given(poses, st.floats(0.0, 500.0), st.floats(-np.pi, np.pi))
def test_point_from_range_bearing_inverts_range_bearing(q: np.ndarray, r: float, b: float) -> None:
    p = g.point_from_range_bearing(q, r, b)
    r2, b2 = g.range_bearing(q, p)
    scale = 1.0 + np.max(np.abs(q[:2])) + r
    assert abs(r2 - r) <= TOL * scale
    if r > 1e-3:
        assert angle_diff(b2, b) <= TOL * scale / r
    assert in_range(b2)


@prop
@given(poses, points)
def test_range_bearing_inverts_point_from_range_bearing(q: np.ndarray, p: np.ndarray) -> None:
    r, b = g.range_bearing(q, p)
    scale = 1.0 + np.max(np.abs(np.concatenate([q[:2], p])))
    np.testing.assert_allclose(g.point_from_range_bearing(q, r, b), p, atol=TOL * scale)
    # the same point in the robot's frame: r (cos b, sin b)
    np.testing.assert_allclose(
        g.transform_to(q, p), [r * np.cos(b), r * np.sin(b)], atol=TOL * scale
    )


# --- motion model -------------------------------------------------------------------

speed = st.floats(-5.0, 5.0, allow_nan=False)
turn = st.floats(-3.0, 3.0, allow_nan=False)
step = st.floats(0.0, 10.0, allow_nan=False)


@prop
@given(poses, speed, turn, step)
def test_motion_step_two_halves(q: np.ndarray, v: float, w: float, dt: float) -> None:
    whole = g.motion_step(q, v, w, dt)
    halves = g.motion_step(g.motion_step(q, v, w, dt / 2), v, w, dt / 2)
    assert_pose_close(whole, halves, scale_of(q, v * dt))


@prop
@given(poses, speed, turn, step)
def test_motion_step_is_compose_of_local_step(q: np.ndarray, v: float, w: float, dt: float) -> None:
    # the step does not depend on where the robot is: q * step(0)
    local = g.motion_step(np.zeros(3), v, w, dt)
    assert_pose_close(g.motion_step(q, v, w, dt), g.compose(q, local), scale_of(q, v * dt))


@prop
@given(poses, speed, st.floats(-1.0, 1.0), step, st.floats(-12.0, -3.0))
def test_motion_step_continuous_as_w_goes_to_zero(
    q: np.ndarray, v: float, sign: float, dt: float, log_w: float
) -> None:
    w = np.copysign(10.0**log_w, sign)
    straight = g.motion_step(q, v, 0.0, dt)
    # the arc deviates from the straight line by about v dt^2 w / 2
    dev = abs(v) * dt * dt * abs(w) + abs(w * dt)
    assert_pose_close(g.motion_step(q, v, w, dt), straight, scale_of(q, v * dt), tol=TOL + dev)


@prop
@given(poses, speed, st.floats(1e-9, 3.0), st.floats(0.0, 10.0))
def test_motion_step_arc_keeps_distance_to_centre(
    q: np.ndarray, v: float, w: float, dt: float
) -> None:
    # a circular arc: the turning centre sits at v/w to the left and stays put
    radius = v / w
    centre = q[:2] + radius * np.array([-np.sin(q[2]), np.cos(q[2])])
    end = g.motion_step(q, v, w, dt)
    end_centre = end[:2] + radius * np.array([-np.sin(end[2]), np.cos(end[2])])
    np.testing.assert_allclose(end_centre, centre, atol=1e-9 * (1 + abs(radius) + 1e3))


def test_motion_step_straight_line() -> None:
    end = g.motion_step([1.0, 2.0, np.pi / 2], 0.5, 0.0, 4.0)
    np.testing.assert_allclose(end, [1.0, 4.0, np.pi / 2], atol=1e-12)


def test_motion_step_quarter_circle() -> None:
    # v = 1, w = pi/2 for 1 s: a quarter circle of radius 2/pi to the left
    end = g.motion_step([0.0, 0.0, 0.0], 1.0, np.pi / 2, 1.0)
    r = 2.0 / np.pi
    np.testing.assert_allclose(end, [r, r, np.pi / 2], atol=1e-12)


# --- batching ---------------------------------------------------------------------

pose_arrays = hnp.arrays(
    np.float64, st.tuples(st.integers(1, 4), st.just(3)), elements=st.floats(-100, 100)
)


@prop
@given(pose_arrays, st.integers(1, 3))
def test_batched_matches_one_by_one(a: np.ndarray, m: int) -> None:
    rng = np.random.default_rng([len(a), m])
    b = rng.uniform(-10, 10, (m, 1, 3))
    p = rng.uniform(-10, 10, (m, len(a), 2))
    # (m, 1, 3) against (n, 3) broadcasts to (m, n, 3)
    ab = g.compose(b, a)
    assert ab.shape == (m, len(a), 3)
    tf = g.transform_from(a, p)
    assert tf.shape == (m, len(a), 2)
    r, br = g.range_bearing(a, p)
    assert r.shape == br.shape == (m, len(a))
    moved = g.motion_step(a, 1.0, rng.uniform(-1, 1, (m, 1)), 0.5)
    assert moved.shape == (m, len(a), 3)
    for i in range(m):
        for j in range(len(a)):
            np.testing.assert_array_equal(ab[i, j], g.compose(b[i, 0], a[j]))
            np.testing.assert_array_equal(tf[i, j], g.transform_from(a[j], p[i, j]))
            np.testing.assert_array_equal(g.between(b, a)[i, j], g.between(b[i, 0], a[j]))
            np.testing.assert_array_equal(g.inverse(a)[j], g.inverse(a[j]))
            np.testing.assert_array_equal(g.transform_to(a, p)[i, j], g.transform_to(a[j], p[i, j]))
            assert r[i, j] == g.range_bearing(a[j], p[i, j])[0]
            assert br[i, j] == g.range_bearing(a[j], p[i, j])[1]
            back = g.point_from_range_bearing(a, r, br)
            np.testing.assert_array_equal(
                back[i, j], g.point_from_range_bearing(a[j], r[i, j], br[i, j])
            )
    assert g.rotation(a[:, 2]).shape == (len(a), 2, 2)
    assert g.wrap_angle(a).shape == a.shape


@prop
@given(heading, points)
def test_rotate_and_perp_are_rotations_of_rows(theta: float, p: np.ndarray) -> None:
    assert np.allclose(g.rotate(theta, p), g.transform_from(np.array([0.0, 0.0, theta]), p))
    assert np.allclose(g.rotate(theta, p), g.rotation(theta) @ p)
    assert np.allclose(g.perp(p), g.rotate(np.pi / 2, p), atol=TOL * (1 + np.abs(p).max()))


def numeric_jacobian(
    f: Callable[[FloatArray], FloatArray], x: FloatArray, h: float = 1e-6
) -> FloatArray:
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = h
        diff = f(x + dx) - f(x - dx)
        diff[2] = g.wrap_angle(diff[2])
        cols.append(diff / (2 * h))
    return np.column_stack(cols)


def test_covariance_propagation_matches_numeric_jacobians() -> None:
    rng = np.random.default_rng(2)
    a = np.array([3.0, -1.0, 2.5])
    b = np.array([-4.0, 6.0, -1.2])
    ca = random_covs(rng, 1, 1.0)[0]
    ca3 = np.zeros((3, 3))
    ca3[:2, :2] = ca
    ca3[2, 2] = 0.3
    cb3 = ca3[::-1, ::-1].copy()
    tf, cov = g.compose_with_cov(a, ca3, b, cb3)
    ja = numeric_jacobian(lambda x: g.compose(x, b), a)
    jb = numeric_jacobian(lambda x: g.compose(a, x), b)
    assert np.allclose(tf, g.compose(a, b))
    assert np.allclose(cov, ja @ ca3 @ ja.T + jb @ cb3 @ jb.T, atol=1e-7)
    inv, icov = g.inverse_with_cov(a, ca3)
    ji = numeric_jacobian(g.inverse, a)
    assert np.allclose(inv, g.inverse(a))
    assert np.allclose(icov, ji @ ca3 @ ji.T, atol=1e-7)
