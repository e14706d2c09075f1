"""Merge aligned local maps into one global map (paper eqs. 1-2 and 10-11).

Each aligned robot's landmarks are moved into the global frame by its placement; the
landmarks several robots hold (same signature) are fused in information form, which is
eqs. 10-11 generalised to any number of estimates and independent of their order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ccslam.arrays import FloatArray, IntArray
from ccslam.errors import AlignmentError
from ccslam.geometry import rotation, wrap_angle
from ccslam.records import GlobalMap, LocalMap, Placement

#: squared Mahalanobis distance beyond which two same-signature estimates conflict:
#: chi-square with 2 degrees of freedom at 99.9 %.
DEFAULT_GATE = -2.0 * math.log(0.001)


def transform_landmarks(
    global_from_robot: FloatArray,
    cov_transform: FloatArray | None,
    mean: FloatArray,
    cov: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Landmarks from a robot's frame to the global frame, with their covariances.

    Means by eqs. 1-2, ``m = R p + d``. Covariances ``R S R^T + J C J^T``: the rotated
    landmark covariance plus the transform's own uncertainty ``C``, through the Jacobian
    of ``R p + d`` with respect to ``(dx, dy, theta)`` at the point,
    ``J = [[1, 0, -(R p)_y], [0, 1, (R p)_x]]``.

    Parameters
    ----------
    global_from_robot : (3,)
    cov_transform : (3, 3) or ``None`` (no transform uncertainty).
    mean : (L, 2); cov : (L, 2, 2) in the robot's frame.

    Returns
    -------
    mean : (L, 2); cov : (L, 2, 2) in the global frame, symmetric.
    """
    r = rotation(global_from_robot[2])
    rp = mean @ r.T
    out_mean = rp + global_from_robot[:2]
    out_cov = np.einsum("ab,lbc,dc->lad", r, cov, r)
    if cov_transform is not None:
        jac = np.zeros((mean.shape[0], 2, 3))
        jac[:, 0, 0] = jac[:, 1, 1] = 1.0
        jac[:, 0, 2] = -rp[:, 1]
        jac[:, 1, 2] = rp[:, 0]
        out_cov = out_cov + np.einsum("lai,ij,lbj->lab", jac, cov_transform, jac)
    return out_mean, 0.5 * (out_cov + np.swapaxes(out_cov, 1, 2))


def transform_trajectory(global_from_robot: FloatArray, trajectory: FloatArray) -> FloatArray:
    """Rows ``[t, x, y, theta]`` from a robot's frame to the global frame.

    Parameters
    ----------
    global_from_robot : (3,); trajectory : (T, 4)

    Returns
    -------
    (T, 4): positions by eqs. 1-2, headings plus the transform's rotation, wrapped.
    """
    r = rotation(global_from_robot[2])
    xy = trajectory[:, 1:3] @ r.T + global_from_robot[:2]
    th = wrap_angle(trajectory[:, 3] + global_from_robot[2])
    return np.column_stack([trajectory[:, 0], xy, th])


def _check_spd(robot: int, m: LocalMap) -> None:
    """Refuse a local map whose landmark covariances are not symmetric positive definite."""
    c = m.cov
    det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] * c[:, 1, 0]
    asym = np.abs(c[:, 0, 1] - c[:, 1, 0]) > 1e-9 * (np.abs(c[:, 0, 0]) + np.abs(c[:, 1, 1]))
    bad = ~(np.isfinite(det) & (det > 0.0) & (c[:, 0, 0] > 0.0)) | asym
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise AlignmentError(
            f"merge_maps: robot {robot}'s landmark {m.sig[k]} has a covariance that is not "
            f"symmetric positive definite ({c[k].tolist()})"
        )


def merge_maps(
    maps: Mapping[int, LocalMap],
    placements: Mapping[int, Placement],
    *,
    gate: float = DEFAULT_GATE,
) -> GlobalMap:
    """The global map: every aligned robot's landmarks in the master's frame, fused.

    1. Each aligned robot's landmarks go to the global frame (:func:`transform_landmarks`:
       eqs. 1-2 and ``R S R^T`` plus the alignment's uncertainty). A placement without a
       covariance adds none. Unaligned robots' landmarks are left out.
    2. The estimates of one signature are taken in order of increasing ``det(cov)`` (ties
       by robot id), so the order of ``maps`` and ``placements`` does not matter. The first
       (best-determined) starts the landmark; each next one is tested against the fusion
       so far, ``(x - m)^T (S + C)^-1 (x - m) <= gate``: if it passes it joins, else it is a
       conflict, dropped and counted. The joined estimates are fused in information form,
       ``S = (sum_i S_i^-1)^-1``, ``m = S sum_i S_i^-1 m_i``: for two estimates exactly
       eqs. 10-11 (``S = S_1 - S_1 (S_1 + S_2)^-1 S_1``, ``m = m_1 + S_1 (S_1 + S_2)^-1
       (m_2 - m_1)``), written symmetrically in the two.
    3. ``GlobalMap.robots`` lists, per landmark, every aligned robot whose local map held
       it (the format spec's meaning), fused or dropped as a conflict alike; the conflicts
       are counted in ``conflicts``.

    The fusion treats the estimates as independent; the alignment uncertainty a robot adds
    to all its landmarks is in fact shared by them, which this ignores.

    Parameters
    ----------
    maps : robot id to its local map.
    placements : robot id to its placement (:func:`ccslam.placement.place_robots`), one per
        map; exactly one has method ``"master"``.
    gate : squared Mahalanobis distance of a conflict (default chi-square 2 dof, 99.9 %).

    Returns
    -------
    GlobalMap with signatures sorted, trajectories of the aligned robots in the global
    frame, and every placement.
    """
    master = _check_inputs(maps, placements)
    sig, robot, mean, cov, trajectories = _in_global_frame(maps, placements)
    if sig.size == 0:
        return GlobalMap(
            master,
            sig,
            np.zeros((0, 2)),
            np.zeros((0, 2, 2)),
            (),
            dict(placements),
            trajectories,
            0,
        )
    usig, out_mean, out_cov, robots, conflicts = _fuse(sig, robot, mean, cov, gate)
    return GlobalMap(
        master,
        usig,
        out_mean,
        out_cov,
        robots,
        dict(placements),
        trajectories,
        conflicts,
    )


def _check_inputs(maps: Mapping[int, LocalMap], placements: Mapping[int, Placement]) -> int:
    """The master's id, after checking that maps and placements name the same robots."""
    masters = sorted(r for r, p in placements.items() if p.method == "master")
    if len(masters) != 1:
        raise AlignmentError(f"merge_maps: need exactly one master placement, got {masters}")
    if set(maps) != set(placements):
        raise AlignmentError(
            f"merge_maps: maps are for robots {sorted(maps)} but placements for "
            f"{sorted(placements)}; each robot needs both"
        )
    for rid, m in maps.items():
        if m.robot != rid:
            raise AlignmentError(f"merge_maps: maps[{rid}] holds robot {m.robot}'s map")
    return masters[0]


def _in_global_frame(
    maps: Mapping[int, LocalMap], placements: Mapping[int, Placement]
) -> tuple[IntArray, IntArray, FloatArray, FloatArray, dict[int, FloatArray]]:
    """Step 1: every aligned robot's landmarks and trajectory in the global frame.

    Returns
    -------
    sig, robot : (N,) int64 each estimate's signature and robot, robots ascending;
    mean : (N, 2); cov : (N, 2, 2); trajectories : robot id to its ``(T, 4)``.
    """
    sig_parts: list[IntArray] = []
    robot_parts: list[IntArray] = []
    mean_parts: list[FloatArray] = []
    cov_parts: list[FloatArray] = []
    trajectories: dict[int, FloatArray] = {}
    for rid in sorted(maps):
        pl, m = placements[rid], maps[rid]
        if pl.transform is None:
            continue
        _check_spd(rid, m)
        mean, cov = transform_landmarks(pl.transform, pl.cov, m.mean, m.cov)
        sig_parts.append(m.sig.astype(np.int64))
        robot_parts.append(np.full(m.sig.size, rid, dtype=np.int64))
        mean_parts.append(mean)
        cov_parts.append(cov)
        trajectories[rid] = transform_trajectory(pl.transform, m.trajectory)
    if not sig_parts:
        return (
            np.zeros(0, dtype=np.int64),
            np.zeros(0, dtype=np.int64),
            np.zeros((0, 2)),
            np.zeros((0, 2, 2)),
            trajectories,
        )
    return (
        np.concatenate(sig_parts),
        np.concatenate(robot_parts),
        np.concatenate(mean_parts),
        np.concatenate(cov_parts),
        trajectories,
    )


def _fuse(
    sig: IntArray, robot: IntArray, mean: FloatArray, cov: FloatArray, gate: float
) -> tuple[IntArray, FloatArray, FloatArray, tuple[tuple[int, ...], ...], int]:
    """Steps 2-3: the estimates ``(N,)`` of each signature gated and fused.

    Returns
    -------
    sig : (L,) sorted; mean : (L, 2); cov : (L, 2, 2); robots : per landmark, the robots
    that held it; conflicts : estimates dropped by the gate.
    """
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
    order = np.lexsort((robot, det, sig))
    sig, robot, mean, cov = sig[order], robot[order], mean[order], cov[order]
    usig, start, group_size = np.unique(sig, return_index=True, return_counts=True)
    group = np.repeat(np.arange(usig.size), group_size)
    rank = np.arange(sig.size) - start[group]
    info = np.linalg.inv(cov)
    eta = np.einsum("nab,nb->na", info, mean)

    # eq. 10-11 (covariance-weighted fusion), in information form
    first = rank == 0
    acc_info = info[first].copy()
    acc_eta = eta[first].copy()
    joined = first.copy()
    for k in range(1, int(group_size.max())):
        at = np.flatnonzero(rank == k)
        g = group[at]
        s_cur = np.linalg.inv(acc_info[g])
        m_cur = np.einsum("nab,nb->na", s_cur, acc_eta[g])
        e = mean[at] - m_cur
        d2 = np.einsum("na,nab,nb->n", e, np.linalg.inv(s_cur + cov[at]), e)
        ok = d2 <= gate
        acc_info[g[ok]] += info[at[ok]]  # one member per group at each rank: no clashes
        acc_eta[g[ok]] += eta[at[ok]]
        joined[at[ok]] = True

    out_cov = np.linalg.inv(acc_info)
    out_cov = 0.5 * (out_cov + np.swapaxes(out_cov, 1, 2))
    out_mean = np.einsum("gab,gb->ga", out_cov, acc_eta)
    robots = tuple(
        tuple(sorted(int(x) for x in robot[a : a + n]))
        for a, n in zip(start.tolist(), group_size.tolist(), strict=True)
    )
    return usig.astype(np.int64), out_mean, out_cov, robots, int(np.count_nonzero(~joined))
