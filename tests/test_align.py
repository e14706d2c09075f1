"""Tests of ccslam.align: overlap, RANSAC, rendezvous, the choice and the graph."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _mapfactory import (
    four_robot_world,
    local_trajectory,
    make_map,
    observed_map,
    random_covs,
    sightings,
    world_maps,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ccslam.align import (
    PairAlignment,
    align_pair,
    compose_with_cov,
    fit_rigid_weighted,
    inverse_with_cov,
    overlap,
    pair_alignment_from_dict,
    pair_alignment_to_dict,
    place_robots,
    ransac_align,
    rendezvous_align,
)
from ccslam.errors import AlignmentError
from ccslam.geometry import (
    between,
    compose,
    inverse,
    range_bearing,
    transform_from,
    wrap_angle,
)
from ccslam.records import LocalMap, RobotSightings, SensorNoise

SENSOR = SensorNoise(0.05, 0.005)


def transform_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (rad) of ``truth^-1 * estimate``."""
    e = compose(inverse(truth), estimate)
    return float(np.hypot(e[0], e[1])), abs(float(e[2]))


# ---------------------------------------------------------------------------------------
# overlap and RANSAC


def test_overlap_counts_shared_signatures() -> None:
    rng = np.random.default_rng(0)
    a = make_map(1, np.array([1, 2, 3, 7]), rng.normal(size=(4, 2)), random_covs(rng, 4, 0.1))
    b = make_map(2, np.array([2, 7, 9]), rng.normal(size=(3, 2)), random_covs(rng, 3, 0.1))
    assert overlap(a, b) == overlap(b, a) == 2
    assert overlap(a, make_map(3, np.array([4]), np.zeros((1, 2)), np.eye(2)[None])) == 0


def ransac_case(
    seed: int, n: int, sigma: float, wrong_frac: float, truth: np.ndarray
) -> tuple[LocalMap, LocalMap, np.ndarray]:
    """Target and source maps of ``n`` shared landmarks, ``wrong_frac`` of them displaced
    by 5-20 m in the source (shared signature, wrong position); returns the wrong mask."""
    rng = np.random.default_rng(seed)
    world = rng.uniform(-25.0, 25.0, size=(n, 2))
    sig = rng.permutation(n).astype(np.int64) + 1
    target = observed_map(rng, 1, np.zeros(3), sig, world, sigma=sigma)
    source = observed_map(rng, 2, truth, sig, world, sigma=sigma)
    wrong = np.zeros(n, dtype=bool)
    wrong[rng.choice(n, size=round(wrong_frac * n), replace=False)] = True
    order = np.argsort(sig)
    wrong_sorted = wrong[order]
    ang = rng.uniform(-np.pi, np.pi, size=int(wrong.sum()))
    dist = rng.uniform(5.0, 20.0, size=ang.size)
    mean = source.mean.copy()
    mean[wrong_sorted] += np.column_stack([dist * np.cos(ang), dist * np.sin(ang)])
    source = make_map(2, source.sig, mean, source.cov)
    return target, source, wrong_sorted


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(12, 60),
    sigma=st.floats(0.01, 0.3),
    truth=st.tuples(st.floats(-80.0, 80.0), st.floats(-80.0, 80.0), st.floats(-math.pi, math.pi)),
)
def test_ransac_recovers_transform_despite_30_percent_wrong_correspondences(
    seed: int, n: int, sigma: float, truth: tuple[float, float, float]
) -> None:
    target, source, wrong = ransac_case(seed, n, sigma, 0.3, np.array(truth))
    res = ransac_align(target, source, np.random.default_rng(seed))
    assert res.transform is not None, res.reason
    assert res.cov is not None
    # every displaced correspondence rejected, nearly every good one kept
    inlier = np.isin(target.sig, res.inlier_sig)
    assert not np.any(inlier & wrong)
    assert inlier[~wrong].mean() >= 0.8
    # the error is within a few standard deviations of what the noise allows: positions
    # carry at most sqrt(2) sigma per axis on each side, so sigma_pair = 2 sigma
    k = int((~wrong).sum())
    sigma_pair = 2.0 * sigma
    pts = target.mean[~wrong]
    spread = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))))
    # compare the two transforms where the landmarks are, not at the far-away origin: a
    # fit of k points errs by sigma_pair / sqrt(k) at their centroid, growing with the
    # distance from it through the rotation error
    reach = float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
    est_pts = transform_from(res.transform, source.mean[~wrong])
    true_pts = transform_from(np.array(truth), source.mean[~wrong])
    bound = 6.0 * sigma_pair / math.sqrt(k) * (1.0 + reach / spread)
    assert np.max(np.linalg.norm(est_pts - true_pts, axis=1)) < bound
    _, rot_err = transform_error(res.transform, np.array(truth))
    assert rot_err < 6.0 * sigma_pair / (math.sqrt(k) * spread)


def test_ransac_covariance_matches_its_spread() -> None:
    """Across repeated noise the reported covariance is the error's covariance (NEES ~ 3)."""
    truth = np.array([3.0, -2.0, 0.7])
    nees = []
    for seed in range(60):
        target, source, _ = ransac_case(seed, 25, 0.1, 0.3, truth)
        res = ransac_align(target, source, np.random.default_rng(seed))
        assert res.transform is not None
        assert res.cov is not None
        e = res.transform - truth
        e[2] = wrap_angle(e[2])
        nees.append(float(e @ np.linalg.solve(res.cov, e)))
    # sigma_extra (0.1 m) and the chi^2 inflation make the covariance conservative
    assert 0.3 < np.mean(nees) < 4.5


def test_ransac_is_deterministic_from_the_generator() -> None:
    target, source, _ = ransac_case(5, 30, 0.1, 0.3, np.array([1.0, 2.0, -2.5]))
    a = ransac_align(target, source, np.random.default_rng([7, 2, 1]))
    b = ransac_align(target, source, np.random.default_rng([7, 2, 1]))
    assert a.transform is not None
    assert b.transform is not None
    assert np.array_equal(a.transform, b.transform)
    assert np.array_equal(a.inlier_sig, b.inlier_sig)
    assert a.iterations == b.iterations


def test_ransac_stops_early_when_all_agree() -> None:
    target, source, _ = ransac_case(3, 30, 0.05, 0.0, np.array([1.0, 2.0, 0.3]))
    res = ransac_align(target, source, np.random.default_rng(0), iterations=5000, batch=16)
    assert res.transform is not None
    assert res.iterations == 16
    assert res.inliers == 30


def test_ransac_refuses_degenerate_input() -> None:
    rng = np.random.default_rng(1)
    cov = random_covs(rng, 3, 0.1)
    one = ransac_align(
        make_map(1, np.array([1, 2]), rng.normal(size=(2, 2)), cov[:2]),
        make_map(2, np.array([2, 3]), rng.normal(size=(2, 2)), cov[:2]),
        rng,
    )
    assert one.transform is None
    assert one.cov is None
    assert "share 1" in one.reason
    same = np.tile([[4.0, 5.0]], (3, 1))
    coincident = ransac_align(
        make_map(1, np.array([1, 2, 3]), same, cov),
        make_map(2, np.array([1, 2, 3]), rng.normal(size=(3, 2)), cov),
        rng,
    )
    assert coincident.transform is None
    assert "coincident" in coincident.reason
    # twelve shared signatures, positions unrelated: no consistent set of 4
    noise = ransac_align(
        make_map(1, np.arange(12), rng.uniform(0, 50, (12, 2)), random_covs(rng, 12, 0.05)),
        make_map(2, np.arange(12), rng.uniform(0, 50, (12, 2)), random_covs(rng, 12, 0.05)),
        rng,
    )
    assert noise.transform is None
    assert "agree" in noise.reason


def test_weighted_fit_prefers_the_better_determined_points() -> None:
    """A point with a large covariance pulls the fit less than the others."""
    truth = np.array([1.0, -1.0, 0.4])
    src = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    tgt = transform_from(truth, src)
    tgt[3] += [0.5, 0.0]  # one point disagrees
    small = np.tile(0.01 * np.eye(2), (4, 1, 1))
    loose = small.copy()
    loose[3] = 100.0 * np.eye(2)
    fit_equal = fit_rigid_weighted(tgt, src, small, np.zeros_like(small))
    fit_loose = fit_rigid_weighted(tgt, src, loose, np.zeros_like(small))
    assert fit_equal is not None
    assert fit_loose is not None
    assert transform_error(fit_loose[0], truth)[0] < 0.1 * transform_error(fit_equal[0], truth)[0]
    assert fit_rigid_weighted(tgt[:1], src[:1], small[:1], small[:1]) is None


# ---------------------------------------------------------------------------------------
# rendezvous


def printed_eqs_7_9(
    pose1: np.ndarray, pose2: np.ndarray, meas: tuple[float, float, float, float]
) -> np.ndarray:
    """The paper's eqs. 7-9 exactly as printed (the errata say they are wrong)."""
    x1, y1, phi1 = pose1
    x2, y2, phi2 = pose2
    r1, b1, r2, b2 = meas
    rho = 0.5 * (r1 + r2)
    theta_p = math.pi + b1 - b2
    big = phi1 + theta_p - phi2  # eq. 9
    dx = x1 + rho * math.cos(phi1 + theta_p) - (x2 * math.cos(big) - y2 * math.sin(big))
    dy = y1 + rho * math.cos(phi1 + theta_p) - (x2 * math.sin(big) + y2 * math.cos(big))
    return np.array([dx, dy, float(wrap_angle(big))])


def derived_eqs_7_9(
    pose1: np.ndarray, pose2: np.ndarray, meas: tuple[float, float, float, float]
) -> np.ndarray:
    """The docstring's derivation, written out independently of the library."""
    x1, y1, phi1 = pose1
    x2, y2, phi2 = pose2
    r1, b1, r2, b2 = meas
    rho = 0.5 * (r1 + r2)
    big = math.pi + phi1 + b1 - phi2 - b2
    dx = x1 + rho * math.cos(phi1 + b1) - (x2 * math.cos(big) - y2 * math.sin(big))
    dy = y1 + rho * math.sin(phi1 + b1) - (x2 * math.sin(big) + y2 * math.cos(big))
    return np.array([dx, dy, float(wrap_angle(big))])


def meeting(
    rng: np.random.Generator, quadrant: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random transform and poses with every heading in ``quadrant`` (0..3).

    Returns ``a_from_b``, A's pose in A's frame, B's pose in A's frame and B's in B's.
    """

    def heading() -> float:
        return float(wrap_angle(quadrant * math.pi / 2 + rng.uniform(0.05, math.pi / 2 - 0.05)))

    a_from_b = np.array([*rng.uniform(-40.0, 40.0, 2), heading()])
    pose_a = np.array([*rng.uniform(-30.0, 30.0, 2), heading()])
    b_heading_in_a = float(wrap_angle(a_from_b[2] + heading()))
    direction = rng.uniform(-np.pi, np.pi)
    offset = rng.uniform(2.0, 15.0) * np.array([math.cos(direction), math.sin(direction)])
    pose_b_in_a = np.array([*(pose_a[:2] + offset), b_heading_in_a])
    pose_b = between(a_from_b, pose_b_in_a)
    return a_from_b, pose_a, pose_b_in_a, pose_b


def one_pair_maps(
    pose_a: np.ndarray, pose_b_in_a: np.ndarray, pose_b: np.ndarray, t: float = 10.0
) -> tuple[LocalMap, LocalMap, tuple[float, float, float, float]]:
    r1, b1 = range_bearing(pose_a, pose_b_in_a[:2])
    r2, b2 = range_bearing(pose_b_in_a, pose_a[:2])
    sa = RobotSightings(np.array([t]), np.array([2]), r1[None], b1[None], pose_a[None])
    sb = RobotSightings(np.array([t]), np.array([1]), r2[None], b2[None], pose_b[None])
    traj_a = np.array([[t, *pose_a]])
    traj_b = np.array([[t, *pose_b]])
    z = np.zeros((0, 2))
    a = make_map(1, np.zeros(0, np.int64), z, np.zeros((0, 2, 2)), trajectory=traj_a, sightings=sa)
    b = make_map(2, np.zeros(0, np.int64), z, np.zeros((0, 2, 2)), trajectory=traj_b, sightings=sb)
    return a, b, (float(r1), float(b1), float(r2), float(b2))


@pytest.mark.parametrize("quadrant", [0, 1, 2, 3])
def test_rendezvous_is_exact_on_exact_sightings_and_the_printed_eqs_are_not(
    quadrant: int,
) -> None:
    rng = np.random.default_rng(100 + quadrant)
    printed_errors = []
    for _ in range(25):
        a_from_b, pose_a, pose_b_in_a, pose_b = meeting(rng, quadrant)
        a, b, meas = one_pair_maps(pose_a, pose_b_in_a, pose_b)
        res = rendezvous_align(a, b)
        assert res.transform is not None, res.reason
        assert res.kind == "mutual"
        assert res.used == 1
        t_err, r_err = transform_error(res.transform, a_from_b)
        assert t_err < 1e-9
        assert r_err < 1e-12
        derived = derived_eqs_7_9(pose_a, pose_b, meas)
        assert np.allclose(derived[:2], a_from_b[:2], atol=1e-9)
        printed = printed_eqs_7_9(pose_a, pose_b, meas)
        assert abs(float(wrap_angle(printed[2] - a_from_b[2]))) < 1e-12  # eq. 9 holds
        printed_errors.append(float(np.hypot(*(printed[:2] - a_from_b[:2]))))
    # eqs. 7-8 as printed miss by metres in every quadrant, not by rounding
    assert min(printed_errors) > 1e-3
    assert np.median(printed_errors) > 1.0


def moving_pair(
    rng: np.random.Generator, *, dt: float, bad_pair: bool = False, noise: SensorNoise | None = None
) -> tuple[LocalMap, LocalMap, np.ndarray]:
    """Two robots circling near each other for 20 s; A sights B at t, B sights A at t + dt."""
    a_from_b = np.array([*rng.uniform(-30.0, 30.0, 2), rng.uniform(-np.pi, np.pi)])
    t = np.arange(0.0, 20.0, 0.25)
    ang = 0.1 * t
    path_a = np.column_stack([t, 5 * np.cos(ang), 5 * np.sin(ang), wrap_angle(ang + np.pi / 2)])
    path_b = np.column_stack(
        [t, 8 + 3 * np.cos(-ang), 2 + 3 * np.sin(-ang), wrap_angle(-ang - np.pi / 2)]
    )
    # A's frame is the world here; B's frame is placed by a_from_b
    start_a = np.zeros(3)
    start_b = a_from_b
    ts = t[::4]
    xa = lambda tt: np.column_stack(  # noqa: E731
        [np.interp(tt, t, path_a[:, k]) for k in (1, 2)]
        + [np.interp(tt, t, np.unwrap(path_a[:, 3]))]
    )
    xb = lambda tt: np.column_stack(  # noqa: E731
        [np.interp(tt, t, path_b[:, k]) for k in (1, 2)]
        + [np.interp(tt, t, np.unwrap(path_b[:, 3]))]
    )
    sa = sightings(ts, np.full(ts.size, 2), xa(ts), xb(ts)[:, :2], start_a, rng=rng, sensor=noise)
    sb = sightings(
        ts + dt,
        np.full(ts.size, 1),
        xb(ts + dt),
        xa(ts + dt)[:, :2],
        start_b,
        rng=rng,
        sensor=noise,
    )
    if bad_pair:
        bearing = sb.bearing.copy()
        bearing[3] = wrap_angle(bearing[3] + 1.0)
        sb = RobotSightings(sb.t, sb.other, sb.range, bearing, sb.pose)
    tt = np.arange(0.0, 20.0 + 1.0, 0.25)
    z = np.zeros((0, 2))
    zc = np.zeros((0, 2, 2))
    sensor = noise or SENSOR
    a = make_map(
        1,
        np.zeros(0, np.int64),
        z,
        zc,
        trajectory=local_trajectory(start_a, np.column_stack([tt, xa(tt)])),
        sightings=sa,
        sensor=sensor,
    )
    b = make_map(
        2,
        np.zeros(0, np.int64),
        z,
        zc,
        trajectory=local_trajectory(start_b, np.column_stack([tt, xb(tt)])),
        sightings=sb,
        sensor=sensor,
    )
    return a, b, a_from_b


def test_rendezvous_combines_every_pair_and_gates_a_bad_one() -> None:
    a, b, truth = moving_pair(np.random.default_rng(3), dt=0.0, bad_pair=True)
    res = rendezvous_align(a, b)
    assert res.transform is not None
    assert res.available == 20
    assert res.used == 19
    t_err, r_err = transform_error(res.transform, truth)
    assert t_err < 1e-9
    assert r_err < 1e-12


def test_rendezvous_corrects_for_the_time_between_the_two_sightings() -> None:
    a, b, truth = moving_pair(np.random.default_rng(4), dt=0.25)
    res = rendezvous_align(a, b, window=0.3)
    assert res.kind == "mutual"
    assert res.used == 20
    assert res.transform is not None
    t_err, r_err = transform_error(res.transform, truth)
    assert t_err < 1e-6
    assert r_err < 1e-8
    # outside the window there is no mutual pair; the one-way sightings still align
    one_way = rendezvous_align(a, b, window=0.1)
    assert one_way.kind == "one-way"
    assert one_way.transform is not None
    t_err, r_err = transform_error(one_way.transform, truth)
    assert t_err < 1e-6
    assert r_err < 1e-8


def test_rendezvous_noise_gives_errors_its_covariance_explains() -> None:
    nees = []
    for seed in range(40):
        a, b, truth = moving_pair(np.random.default_rng(seed), dt=0.0, noise=SENSOR)
        res = rendezvous_align(a, b)
        assert res.transform is not None
        assert res.cov is not None
        e = res.transform - truth
        e[2] = wrap_angle(e[2])
        nees.append(float(e @ np.linalg.solve(res.cov, e)))
    assert 1.5 < np.mean(nees) < 5.0


def test_one_way_sightings_of_a_robot_standing_still_fix_no_rotation() -> None:
    rng = np.random.default_rng(9)
    a_from_b = np.array([4.0, 1.0, 0.5])
    t = np.arange(0.0, 5.0, 0.5)
    path_a = np.column_stack([t, t, np.zeros_like(t), np.zeros_like(t)])
    b_world = np.tile([[3.0, 6.0, 1.0]], (t.size, 1))
    sa = sightings(t, np.full(t.size, 2), path_a[:, 1:], b_world[:, :2], np.zeros(3), rng=rng)
    z, zc = np.zeros((0, 2)), np.zeros((0, 2, 2))
    a = make_map(1, np.zeros(0, np.int64), z, zc, trajectory=path_a, sightings=sa)
    b = make_map(
        2,
        np.zeros(0, np.int64),
        z,
        zc,
        trajectory=local_trajectory(a_from_b, np.column_stack([t, b_world])),
    )
    res = rendezvous_align(a, b)
    assert res.transform is None
    assert "did not move" in res.reason
    none = rendezvous_align(a, make_map(2, np.zeros(0, np.int64), z, zc))
    assert none.transform is None
    assert none.kind == "none"


def test_rendezvous_rejects_nonpositive_sigmas() -> None:
    a, b, _ = moving_pair(np.random.default_rng(0), dt=0.0)
    with pytest.raises(AlignmentError, match="sigmas"):
        rendezvous_align(a, b, sigma_range=0.0)


# ---------------------------------------------------------------------------------------
# the choice and the graph


def branch_maps(
    *, shared: int, wrong: bool = False, meet: bool = False, seed: int = 0
) -> tuple[LocalMap, LocalMap, np.ndarray]:
    """Robot 1 (target) and 2 (source) sharing ``shared`` landmarks (all displaced in the
    source when ``wrong``), with mutual sightings when ``meet``."""
    rng = np.random.default_rng(seed)
    truth = np.array([12.0, -7.0, 2.2])
    own = 20
    world = rng.uniform(0.0, 40.0, size=(2 * own + shared, 2))
    sig = np.arange(world.shape[0], dtype=np.int64)
    sig_a = np.r_[sig[:own], sig[own : own + shared]]
    sig_b = np.r_[sig[own : own + shared], sig[own + shared :]]
    kw_a: dict[str, object] = {}
    kw_b: dict[str, object] = {}
    if meet:
        a0, b0, truth = moving_pair(rng, dt=0.0, noise=SENSOR)
        kw_a = {"trajectory": a0.trajectory, "sightings": a0.sightings, "sensor": SENSOR}
        kw_b = {"trajectory": b0.trajectory, "sightings": b0.sightings, "sensor": SENSOR}
    a = observed_map(rng, 1, np.zeros(3), sig_a, world[sig_a], sigma=0.05, **kw_a)
    b = observed_map(rng, 2, truth, sig_b, world[sig_b], sigma=0.05, **kw_b)
    if wrong:
        mean = b.mean.copy()
        mean[np.isin(b.sig, sig_a)] = rng.uniform(0.0, 300.0, size=(shared, 2))
        b = LocalMap(2, b.sig, mean, b.cov, b.trajectory, b.sightings, 0.0, sensor=b.sensor)
    return a, b, truth


@pytest.mark.parametrize(
    ("shared", "wrong", "meet", "method", "fallback"),
    [
        (15, False, False, "ransac", False),  # overlap > 10: RANSAC
        (3, False, True, "rendezvous", False),  # overlap <= 10: rendezvous
        (15, True, True, "rendezvous", True),  # RANSAC finds no consensus: rendezvous
        (8, False, False, "ransac", True),  # no sightings at all: RANSAC on 8 landmarks
        (10, False, True, "rendezvous", False),  # exactly the threshold: rendezvous
    ],
)
def test_align_pair_branches(
    shared: int, wrong: bool, meet: bool, method: str, fallback: bool
) -> None:
    a, b, truth = branch_maps(shared=shared, wrong=wrong, meet=meet)
    pa = align_pair(a, b, np.random.default_rng(0))
    assert pa.method == method, pa.reason
    assert pa.overlap == shared
    assert ("fell back" in pa.reason) == fallback
    assert pa.transform is not None
    t_err, r_err = transform_error(pa.transform, truth)
    assert t_err < 0.3
    assert r_err < math.radians(0.5)


def test_align_pair_reports_none_when_both_fail() -> None:
    a, b, _ = branch_maps(shared=1)
    pa = align_pair(a, b, np.random.default_rng(0))
    assert pa.method == "none"
    assert pa.transform is None
    assert pa.cov is None
    assert "fell back" in pa.reason
    assert "failed too" in pa.reason
    with pytest.raises(AlignmentError, match="both robot 1"):
        align_pair(a, a, np.random.default_rng(0))


def test_pair_alignment_survives_json() -> None:
    a, b, _ = branch_maps(shared=15)
    for pa in (
        align_pair(a, b, np.random.default_rng(0)),
        align_pair(*branch_maps(shared=1)[:2], np.random.default_rng(0)),
    ):
        back = pair_alignment_from_dict(json.loads(json.dumps(pair_alignment_to_dict(pa))))
        assert back.method == pa.method
        assert back.reason == pa.reason
        assert (back.target, back.source, back.overlap, back.support) == (
            pa.target,
            pa.source,
            pa.overlap,
            pa.support,
        )
        if pa.transform is None:
            assert back.transform is None
        else:
            assert back.transform is not None
            assert back.cov is not None
            assert pa.cov is not None
            assert np.array_equal(back.transform, pa.transform)
            assert np.array_equal(back.cov, pa.cov)
    bad = pair_alignment_to_dict(align_pair(a, b, np.random.default_rng(0)))
    bad["transform"] = None
    with pytest.raises(AlignmentError, match="null exactly"):
        pair_alignment_from_dict(bad)
    bad = pair_alignment_to_dict(align_pair(a, b, np.random.default_rng(0)))
    del bad["reason"]
    with pytest.raises(AlignmentError, match="malformed"):
        pair_alignment_from_dict(bad)


def numeric_jacobian(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = h
        diff = f(x + dx) - f(x - dx)
        diff[2] = wrap_angle(diff[2])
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
    tf, cov = compose_with_cov(a, ca3, b, cb3)
    ja = numeric_jacobian(lambda x: compose(x, b), a)
    jb = numeric_jacobian(lambda x: compose(a, x), b)
    assert np.allclose(tf, compose(a, b))
    assert np.allclose(cov, ja @ ca3 @ ja.T + jb @ cb3 @ jb.T, atol=1e-7)
    inv, icov = inverse_with_cov(a, ca3)
    ji = numeric_jacobian(inverse, a)
    assert np.allclose(inv, inverse(a))
    assert np.allclose(icov, ji @ ca3 @ ji.T, atol=1e-7)


def edge(
    target: int, source: int, tf: np.ndarray, var: float, method: str = "ransac"
) -> PairAlignment:
    return PairAlignment(
        target, source, method, 12, tf, var * np.eye(3), 12, 0.1, f"test edge {target}<-{source}"
    )


def test_place_robots_chains_through_a_third_robot_and_reports_the_unaligned() -> None:
    frames = {1: np.zeros(3), 2: np.array([5.0, 1.0, 0.4]), 3: np.array([-3.0, 8.0, -2.0])}
    frames[4] = np.array([1.0, 1.0, 1.0])
    rel = lambda t, s: between(frames[t], frames[s])  # noqa: E731
    pairs = [
        edge(1, 2, rel(1, 2), 1e-4),
        edge(3, 2, rel(3, 2), 1e-4),  # robot 3 only overlaps robot 2, and as the target
        PairAlignment(1, 3, "none", 2, None, None, 0, None, "overlap 2: nothing worked"),
        PairAlignment(1, 4, "none", 0, None, None, 0, None, "no sightings"),
    ]
    out = place_robots([4, 3, 2, 1], 1, pairs)
    assert out[1].method == "master"
    assert out[1].path == (1,)
    assert out[2].path == (2, 1)
    assert out[3].path == (3, 2, 1)
    assert out[3].via == 2
    assert out[3].overlap == 12
    for r in (2, 3):
        tf = out[r].transform
        assert tf is not None
        assert np.allclose(tf, frames[r], atol=1e-12)
    c2, c3 = out[2].cov, out[3].cov
    assert c2 is not None
    assert c3 is not None
    # uncertainty grows along the chain: robot 3 carries robot 2's and its own edge's
    assert np.trace(c3) > np.trace(c2) + np.trace(pairs[1].cov) - 1e-12  # type: ignore[arg-type]
    assert out[4].method == "unaligned"
    assert out[4].transform is None
    assert "no sightings" in out[4].reason


def test_place_robots_prefers_the_more_reliable_path_and_ignores_input_order() -> None:
    frames = {r: np.array([2.0 * r, -1.0 * r, 0.3 * r]) for r in range(1, 5)}
    rel = lambda t, s: between(frames[t], frames[s])  # noqa: E731
    pairs = [
        edge(1, 4, rel(1, 4), 1.0, "rendezvous"),  # direct but poor
        edge(1, 2, rel(1, 2), 1e-3),
        edge(2, 3, rel(2, 3), 1e-3),
        edge(3, 4, rel(3, 4), 1e-3),
        edge(4, 3, rel(4, 3), 5e-3),  # the same pair aligned the other way, worse
    ]
    ref = place_robots([1, 2, 3, 4], 1, pairs)
    assert ref[4].path == (4, 3, 2, 1)
    assert ref[4].method == "ransac"
    rng = np.random.default_rng(0)
    for _ in range(5):
        order = rng.permutation(len(pairs))
        again = place_robots(rng.permutation([1, 2, 3, 4]).tolist(), 1, [pairs[k] for k in order])
        for r in ref:
            a, b = ref[r], again[r]
            assert (a.method, a.path, a.via, a.overlap, a.reason) == (
                b.method,
                b.path,
                b.via,
                b.overlap,
                b.reason,
            )
            assert a.transform is not None
            assert b.transform is not None
            assert np.array_equal(a.transform, b.transform)
    with pytest.raises(AlignmentError, match="master 9"):
        place_robots([1, 2], 9, [])
    with pytest.raises(AlignmentError, match="not in"):
        place_robots([1, 2], 1, pairs)


# ---------------------------------------------------------------------------------------
# done-when: four robots, local maps from the truth plus noise


def check_four_robots(maps: dict[int, LocalMap], starts: dict[int, np.ndarray]) -> set[str]:
    """Job 2's flow: each follower against every other robot, then the graph. Returns the
    methods used; asserts the rule's method and the accuracy bounds for every robot."""
    master = min(maps)
    pairs = [
        align_pair(maps[o], maps[f], np.random.default_rng([0, f, o]))
        for f in sorted(maps)
        if f != master
        for o in sorted(maps)
        if o != f
    ]
    placements = place_robots(maps, master, pairs)
    used = set()
    for r, pl in placements.items():
        if r == master:
            continue
        assert pl.transform is not None, pl.reason
        assert pl.via is not None
        rule = "ransac" if overlap(maps[pl.via], maps[r]) > 10 else "rendezvous"
        assert pl.method == rule, pl.reason
        truth = between(starts[master], starts[r])
        t_err, r_err = transform_error(pl.transform, truth)
        assert r_err < math.radians(0.5), (r, pl.reason)
        assert t_err < 0.3, (r, pl.reason)
        used.add(pl.method)
    return used


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_four_synthetic_robots_are_aligned_within_the_bounds(seed: int) -> None:
    world = four_robot_world(np.random.default_rng(seed))
    maps = world_maps(np.random.default_rng(seed + 1000), world)
    assert overlap(maps[1], maps[4]) <= 10  # the rendezvous case is really there
    used = check_four_robots(maps, dict(world.starts))
    assert used == {"ransac", "rendezvous"}


def test_four_simulated_robots_are_aligned_within_the_bounds() -> None:
    scenario = pytest.importorskip("ccslam.scenario")
    sim = pytest.importorskip("ccslam.sim")
    sc = scenario.load_scenario("grid100-4robots")
    run = sim.simulate(sc)
    truth = run.truth
    rng = np.random.default_rng(11)
    maps: dict[int, LocalMap] = {}
    for log in run.logs:
        rid = log.robot
        rt = truth.robots[rid]
        seen = np.isin(truth.sig, np.unique(log.lm_sig))
        # the observer's true pose at each robot sighting, from its true trajectory
        tt = rt.trajectory
        poses = np.column_stack(
            [np.interp(log.rb_t, tt[:, 0], tt[:, k]) for k in (1, 2)]
            + [np.interp(log.rb_t, tt[:, 0], np.unwrap(tt[:, 3]))]
        )
        sight = RobotSightings(
            log.rb_t, log.rb_other, log.rb_range, log.rb_bearing, between(rt.start, poses)
        )
        maps[rid] = observed_map(
            rng,
            rid,
            rt.start,
            truth.sig[seen],
            truth.xy[seen],
            sigma=0.05,
            trajectory=local_trajectory(rt.start, tt),
            sightings=sight,
            sensor=log.header.sensor,
        )
    check_four_robots(maps, {r: truth.robots[r].start for r in maps})
