"""FastSLAM 2.0 with known correspondences, vectorised over particles.

Montemerlo et al., IJCAI 2003, and Probabilistic Robotics (PR) table 13.3: each particle
is a sampled robot path and one 2-D EKF per landmark conditioned on it; the signature of
an observation names its landmark. What a log fixes before any particle is drawn (the step
times, each step's noise-free motion and the factor ``L`` of its covariance, the
observations grouped by step) is :mod:`ccslam.schedule`; how a step's poses are drawn is
:mod:`ccslam.proposal`; the landmark EKFs' measurement algebra is :mod:`ccslam.landmark_ekf`.

How one step works
------------------
:func:`run_filter` loops over the step times, never over particles. Each step is five
named parts, on the particle arrays (:class:`_Particles`):

1. *predict* (:func:`ccslam.proposal.predict`): every pose moved by the noise-free motion;
2. *proposal*: when the step's group has known landmarks and its motion is noisy, the
   FastSLAM 2.0 improved proposal (:func:`ccslam.proposal.propose`) draws the poses and
   gives the group's predictive likelihood; otherwise the motion prior
   (:func:`ccslam.proposal.sample_motion_prior`) draws them;
3. *update* (:func:`_update_known`, :func:`_map_new_and_repeated`): the known landmarks'
   EKF updates from the drawn poses; new landmarks initialised from them; a second
   observation of one landmark in one group (rare) applied after the first, against the
   same drawn poses, and weighted by its likelihood at those poses;
4. *weight* (:func:`_reweight`): the incremental log weights added, the log evidence
   accumulated, the weights normalised by log-sum-exp;
5. *resample* (:func:`_resample_if_degenerate`): systematic resampling when the effective
   sample size falls under the threshold.

The FastSLAM 1.0 proposal (``proposal="fastslam1"``) samples the motion prior and weights
every known observation by its likelihood at the sampled pose. The step's standard normals
are drawn by the loop, one ``(3, P)`` block per noisy step; only the loop and the
resampling hold the generator. Everything but *weight* and *resample* is elementwise over
the particle axis, so several islands of one log could later share one run, as particle
arrays of ``B * P`` with per-island reductions in those two.

Storage
-------
Landmark slots are handed out in order of first sighting; since correspondences are
known, every particle has seen the same landmarks, so the seen ones are exactly the first
``n_seen`` slots (a count, not a per-particle mask or a sentinel value). The store is one
growable array ``lm : (P, capacity, 5)`` of ``[x, y, sxx, sxy, syy]``, doubled when full;
it is unpacked to ``lm_mean (P, L, 2)`` and ``lm_cov (P, L, 2, 2)`` at the end. Resampling
index-copies the particle arrays, so duplicates share no memory; the pose histories are not
copied at each resampling but traced back through the resampling indices once, at the end
(:func:`_trace_paths`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ccslam.arrays import FloatArray, IntArray
from ccslam.errors import FilterError
from ccslam.geometry import wrap_angle
from ccslam.landmark_ekf import Innovation, ekf_update, innovation, log_likelihood, new_landmarks
from ccslam.proposal import Chol, predict, propose, sample_motion_prior
from ccslam.records import LocalMap, RobotLog, RobotSightings
from ccslam.resampling import systematic_resample
from ccslam.schedule import Group, Observations, Schedule, build_schedule

Proposal = Literal["fastslam2", "fastslam1"]
PROPOSALS: tuple[Proposal, ...] = ("fastslam2", "fastslam1")

_INITIAL_CAPACITY = 8


@dataclass(frozen=True, slots=True)
class ParticleSet:
    """The whole particle set at the end of a run of :func:`run_filter`.

    Attributes
    ----------
    robot : the robot whose log was filtered.
    t : (T,) step times.
    trajectories : (P, T, 3) every particle's pose history ``[x, y, theta]`` at ``t``,
        in the robot's local frame.
    log_weights : (P,) normalised (their exponentials sum to one).
    sig : (L,) int64 landmark signatures in slot (first-sighting) order, not sorted.
    lm_mean : (P, L, 2); lm_cov : (P, L, 2, 2) each particle's landmark EKFs.
    log_evidence : the island's log marginal likelihood estimate (see :func:`run_island`).
    counts : ``steps``, ``observation_steps``, ``observations``, ``landmarks``,
        ``resamplings``, ``particles``.
    """

    robot: int
    t: FloatArray
    trajectories: FloatArray
    log_weights: FloatArray
    sig: IntArray
    lm_mean: FloatArray
    lm_cov: FloatArray
    log_evidence: float
    counts: dict[str, int]


@dataclass(slots=True)
class _Particles:
    """The particle set while :func:`run_filter` runs; the step functions replace its arrays.

    Attributes
    ----------
    x, y, th : (N,) every particle's pose at the current step.
    lm : (N, capacity, 5) landmark EKFs ``[x, y, sxx, sxy, syy]``; slots ``:n_seen`` mapped.
    n_seen : landmarks mapped so far (the same for every particle: known correspondences).
    log_w : (N,) log weights, normalised after every weighted step.
    """

    x: FloatArray
    y: FloatArray
    th: FloatArray
    lm: FloatArray
    n_seen: int
    log_w: FloatArray

    def pose_columns(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The poses as ``(N, 1)`` columns, against a group's ``K`` landmarks."""
        return self.x[:, None], self.y[:, None], self.th[:, None]


# ------------------------------------------------------------------ update


def _update_known(
    pt: _Particles, lmk: FloatArray, known: Observations, var_r: float, var_b: float
) -> Innovation:
    """EKF-update the group's known landmarks from the drawn poses.

    ``lmk : (N, K, 5)`` their EKFs before the update. Returns the innovations at the drawn
    poses (their likelihood is the weight under the motion-prior proposal).
    """
    inn = innovation(lmk, pt.pose_columns(), known, var_r, var_b)
    pt.lm[:, known.slots] = ekf_update(lmk, inn)
    return inn


def _map_new_and_repeated(
    pt: _Particles, group: Group, inc: FloatArray | None, var_r: float, var_b: float
) -> FloatArray | None:
    """Map the group's first sightings and apply its repeated observations.

    New landmarks (which have no likelihood) are initialised from the drawn poses, the store
    doubled when full; a further observation of a landmark observed earlier in the group
    is an EKF update at the same poses, its likelihood added to ``inc`` (N,) or ``None``.
    Returns the step's incremental log weights so far, (N,) or ``None``.
    """
    if group.new is None and not group.extra:
        return inc
    pose = pt.pose_columns()
    if group.new is not None:
        need = pt.n_seen + group.new.slots.size
        if need > pt.lm.shape[1]:
            grown = np.empty((pt.lm.shape[0], max(need, 2 * pt.lm.shape[1]), 5))
            grown[:, : pt.n_seen] = pt.lm[:, : pt.n_seen]
            pt.lm = grown
        pt.lm[:, group.new.slots] = new_landmarks(pose, group.new, var_r, var_b)
        pt.n_seen = need
    for extra in group.extra:
        lmk = pt.lm[:, extra.slots]
        inn = innovation(lmk, pose, extra, var_r, var_b)
        more = log_likelihood(inn)
        inc = more if inc is None else inc + more
        pt.lm[:, extra.slots] = ekf_update(lmk, inn)
    return inc


def _move_and_map(
    pt: _Particles,
    delta: list[float],
    chol: Chol,
    xi: FloatArray | None,
    group: Group | None,
    *,
    use_fs2: bool,
    var_r: float,
    var_b: float,
) -> FloatArray | None:
    """Predict, propose and update for one step; returns its incremental log weights.

    ``xi : (3, N)`` the step's standard normals (``None`` when its motion is noise-free).
    Returns (N,), or ``None`` when the step observed no landmark with a likelihood.
    """
    prior = predict((pt.x, pt.y, pt.th), delta)
    known = group.known if group is not None else None
    inc: FloatArray | None = None
    if known is not None and use_fs2 and xi is not None:
        lmk = pt.lm[:, known.slots]
        pred = (prior.x[:, None], prior.y[:, None], prior.th[:, None])
        pt.x, pt.y, pt.th, inc = propose(
            prior, chol, innovation(lmk, pred, known, var_r, var_b), xi
        )
        _update_known(pt, lmk, known, var_r, var_b)
    else:
        pt.x, pt.y, pt.th = sample_motion_prior((pt.x, pt.y, pt.th), prior, delta, chol, xi)
        if known is not None:
            inc = log_likelihood(_update_known(pt, pt.lm[:, known.slots], known, var_r, var_b))
    if group is not None:
        inc = _map_new_and_repeated(pt, group, inc, var_r, var_b)
    return inc


# ------------------------------------------------------------------ weight and resample


def _reweight(pt: _Particles, inc: FloatArray, where: str, t: float) -> float:
    """Add the incremental log weights ``inc (N,)`` and normalise the weights.

    Returns the step's log-evidence increment ``log sum_i W_i w_i`` (the log mean
    incremental weight once the weights are uniform). A batch of islands would reduce per
    island here.

    Raises
    ------
    FilterError
        When no particle has a finite weight (``where`` and ``t`` name the step).
    """
    total = pt.log_w + inc
    top = float(total.max())
    if not math.isfinite(top):
        raise FilterError(
            f"{where} t={t}: importance weights "
            f"are {top} for every particle (degenerate landmark geometry)"
        )
    lse = top + math.log(float(np.exp(total - top).sum())) if total.size > 1 else top
    pt.log_w = total - lse
    return lse


def _resample_if_degenerate(
    pt: _Particles, ess_floor: float, rng: np.random.Generator
) -> IntArray | None:
    """Systematic resampling when the effective sample size is under ``ess_floor``.

    The poses and the mapped landmarks are index-copied, the weights made uniform. Returns
    the indices ``idx (N,)`` (particle ``i`` is now a copy of ``idx[i]``), or ``None``.
    """
    ess = 1.0 / float(np.exp(2.0 * pt.log_w).sum())
    if ess < ess_floor:
        idx = systematic_resample(pt.log_w, rng)
        pt.x, pt.y, pt.th = pt.x[idx], pt.y[idx], pt.th[idx]
        pt.lm[:, : pt.n_seen] = pt.lm[idx, : pt.n_seen]
        pt.log_w = np.full(idx.size, -math.log(idx.size))
        return idx
    return None


# ------------------------------------------------------------------ the filter


def _check_arguments(
    log: RobotLog,
    n_particles: int,
    proposal: str,
    resample_threshold: float,
    trajectory_dt: float,
) -> None:
    where = f"{log.source} (robot {log.robot})"
    if n_particles < 1:
        raise FilterError(f"{where}: n_particles must be >= 1, got {n_particles}")
    if proposal not in PROPOSALS:
        raise FilterError(f"{where}: proposal must be one of {PROPOSALS}, got {proposal!r}")
    if not 0.0 <= resample_threshold <= 1.0:
        raise FilterError(
            f"{where}: resample_threshold is a fraction of N in [0, 1], got {resample_threshold}"
        )
    if not (math.isfinite(trajectory_dt) and trajectory_dt > 0.0):
        raise FilterError(f"{where}: trajectory_dt must be > 0 seconds, got {trajectory_dt}")
    m, s = log.header.motion, log.header.sensor
    if not (m.sigma_v >= 0.0 and m.sigma_w >= 0.0):
        raise FilterError(f"{where}: motion sigmas must be >= 0, got {m}")
    if not (s.sigma_range > 0.0 and s.sigma_bearing > 0.0):
        raise FilterError(
            f"{where}: sensor sigmas must be > 0 (a perfect sensor has no likelihood), got {s}"
        )


def run_filter(
    log: RobotLog,
    n_particles: int,
    rng: np.random.Generator,
    *,
    proposal: Proposal = "fastslam2",
    resample_threshold: float = 0.5,
    trajectory_dt: float = 1.0,
) -> ParticleSet:
    """Run FastSLAM over one robot's log and return the whole particle set.

    Parameters
    ----------
    log : one robot's sensor log.
    n_particles : P >= 1.
    rng : the only source of randomness (three normals per particle per noisy step, one
        uniform per resampling).
    proposal : ``"fastslam2"`` (the improved proposal) or ``"fastslam1"`` (motion prior).
    resample_threshold : resample when the effective sample size falls under this
        fraction of P (never after the last step, so that the final weights choose).
    trajectory_dt : the longest gap between two recorded poses, seconds.

    Returns
    -------
    The particle set; see :class:`ParticleSet`.

    Raises
    ------
    FilterError
        On invalid arguments, or when a likelihood is NaN (degenerate geometry: a
        landmark estimate exactly at the robot's position).
    """
    _check_arguments(log, n_particles, proposal, resample_threshold, trajectory_dt)
    P = n_particles
    sch = build_schedule(log, trajectory_dt)
    if sch is None:
        return ParticleSet(
            log.robot,
            np.zeros(0),
            np.zeros((P, 0, 3)),
            np.full(P, -math.log(P)),
            np.zeros(0, dtype=np.int64),
            np.zeros((P, 0, 2)),
            np.zeros((P, 0, 2, 2)),
            0.0,
            _counts(steps=0, obs_steps=0, observations=0, landmarks=0, resamplings=0, P=P),
        )
    return _run(
        log, sch, P, rng, use_fs2=proposal == "fastslam2", resample_threshold=resample_threshold
    )


def _run(
    log: RobotLog,
    sch: Schedule,
    P: int,
    rng: np.random.Generator,
    *,
    use_fs2: bool,
    resample_threshold: float,
) -> ParticleSet:
    """The loop over the step times of :func:`run_filter` (arguments checked)."""
    var_r = log.header.sensor.sigma_range**2
    var_b = log.header.sensor.sigma_bearing**2
    n_steps = sch.t.size
    where = f"{log.source} (robot {log.robot})"
    pt = _Particles(
        np.zeros(P),
        np.zeros(P),
        np.zeros(P),
        np.empty((P, min(_INITIAL_CAPACITY, max(sch.slot_sig.size, 1)), 5)),
        0,
        np.full(P, -math.log(P)),
    )
    poses_at = np.empty((n_steps, 3, P))  # step k's poses, as indexed at step k
    ancestry: list[tuple[int, IntArray]] = []
    log_evidence = 0.0
    ess_floor = resample_threshold * P
    times = sch.t.tolist()
    deltas = sch.delta.tolist()
    chols = sch.chol.tolist()
    noisy = (sch.chol[:, [0, 2, 5]] != 0.0).any(axis=1).tolist()
    for k in range(n_steps):
        xi = rng.standard_normal((3, P)) if noisy[k] else None
        inc = _move_and_map(
            pt, deltas[k], chols[k], xi, sch.groups[k], use_fs2=use_fs2, var_r=var_r, var_b=var_b
        )
        poses_at[k, 0] = pt.x
        poses_at[k, 1] = pt.y
        poses_at[k, 2] = pt.th
        if inc is None:
            continue
        log_evidence += _reweight(pt, inc, where, times[k])
        if P > 1 and k < n_steps - 1:
            idx = _resample_if_degenerate(pt, ess_floor, rng)
            if idx is not None:
                ancestry.append((k, idx))
    hist = _trace_paths(poses_at, ancestry)
    return _particle_set(log, sch, pt, hist, log_evidence=log_evidence, resamplings=len(ancestry))


def _particle_set(
    log: RobotLog,
    sch: Schedule,
    pt: _Particles,
    hist: FloatArray,
    *,
    log_evidence: float,
    resamplings: int,
) -> ParticleSet:
    """The run's result: ``hist (P, T, 3)`` the traced paths, the EKF store unpacked."""
    P, n_seen = pt.x.size, pt.n_seen
    hist[..., 2] = wrap_angle(hist[..., 2])
    store = pt.lm[:, :n_seen]
    lm_mean = np.ascontiguousarray(store[..., :2])
    lm_cov = np.empty((P, n_seen, 2, 2))
    lm_cov[..., 0, 0] = store[..., 2]
    lm_cov[..., 0, 1] = lm_cov[..., 1, 0] = store[..., 3]
    lm_cov[..., 1, 1] = store[..., 4]
    counts = _counts(
        steps=sch.t.size,
        obs_steps=sum(g is not None for g in sch.groups),
        observations=int(log.lm_t.size),
        landmarks=n_seen,
        resamplings=resamplings,
        P=P,
    )
    return ParticleSet(
        log.robot, sch.t, hist, pt.log_w, sch.slot_sig, lm_mean, lm_cov, log_evidence, counts
    )


def _trace_paths(poses_at: FloatArray, ancestry: list[tuple[int, IntArray]]) -> FloatArray:
    """Every final particle's path, traced back through the resamplings.

    Resampling at step ``k`` makes particle ``i`` a copy of particle ``idx[i]``, path
    included; instead of copying the paths (``P x k x 3`` floats at every resampling) the
    filter keeps each step's poses as the particles were indexed at that step and the
    resampling indices, and the paths are gathered here once, in one pass backwards.

    Parameters
    ----------
    poses_at : (T, 3, P) ``[x, y, theta]`` of particle ``i`` at step ``k``, indexed as at
        step ``k`` (before that step's resampling).
    ancestry : ``(k, idx)`` per resampling in step order, ``idx (P,)`` its indices.

    Returns
    -------
    (P, T, 3) the path of each particle of the final set.
    """
    n_steps, _, P = poses_at.shape
    hist = np.empty((P, n_steps, 3))
    line: IntArray = np.arange(P)  # final particle i's ancestor, in the indexing of a segment
    end = n_steps
    for k, idx in reversed(ancestry):
        hist[:, k + 1 : end] = poses_at[k + 1 : end][:, :, line].transpose(2, 0, 1)
        line = idx[line]
        end = k + 1
    hist[:, :end] = poses_at[:end][:, :, line].transpose(2, 0, 1)
    return hist


def _counts(
    *, steps: int, obs_steps: int, observations: int, landmarks: int, resamplings: int, P: int
) -> dict[str, int]:
    return {
        "steps": steps,
        "observation_steps": obs_steps,
        "observations": observations,
        "landmarks": landmarks,
        "resamplings": resamplings,
        "particles": P,
    }


def run_island(
    log: RobotLog,
    n_particles: int,
    rng: np.random.Generator,
    *,
    proposal: Proposal = "fastslam2",
    resample_threshold: float = 0.5,
    trajectory_dt: float = 1.0,
) -> LocalMap:
    """One island of job 1: ``n_particles`` particles resampled among themselves.

    What islands are compared by: ``log_weight``, the island's estimate of the log
    marginal likelihood of the log's observations, ``sum_t log sum_i W_{t-1,i} w_{t,i}``
    (``W`` the normalised weights before step ``t``, ``w`` the incremental importance
    weights; the log mean incremental weight when the weights are uniform, as after a
    resampling or with one particle). Why: it estimates the same quantity, the evidence
    ``p(z_1:T | u_1:T)``, whatever the island's size, so islands of any K, and single
    particles (for which the normalised weight is always 1 and says nothing), are compared
    fairly; and the island whose particles explain the observations best wins. Every
    island of one robot sees the same new landmarks at the same times, so their first
    sightings (which have no likelihood under the filter) contribute nothing to any of them.

    Parameters
    ----------
    log : one robot's sensor log.
    n_particles : K, the island's size.
    rng : seeded by (run seed, robot, task) for a reproducible task.
    proposal, resample_threshold, trajectory_dt : as :func:`run_filter`.

    Returns
    -------
    The local map of the island's chosen particle (the highest final weight): its
    landmarks (sorted by signature), its path at every step time (at least one pose per
    ``trajectory_dt`` seconds of log time, and the pose at every robot sighting), the
    log's robot sightings with that particle's pose at each, ``log_weight`` as above and
    ``counts`` (``steps``, ``observation_steps``, ``observations``, ``landmarks``,
    ``resamplings``, ``particles``).
    """
    ps = run_filter(
        log,
        n_particles,
        rng,
        proposal=proposal,
        resample_threshold=resample_threshold,
        trajectory_dt=trajectory_dt,
    )
    best = int(np.argmax(ps.log_weights))
    order = np.argsort(ps.sig, kind="stable")
    path = ps.trajectories[best]
    at = np.searchsorted(ps.t, log.rb_t)
    cov = ps.lm_cov[best][order]
    return LocalMap(
        robot=log.robot,
        sig=ps.sig[order].copy(),
        mean=ps.lm_mean[best][order],
        cov=0.5 * (cov + np.swapaxes(cov, -1, -2)),
        trajectory=np.column_stack([ps.t, path]),
        sightings=RobotSightings(
            t=np.asarray(log.rb_t, dtype=np.float64).copy(),
            other=np.asarray(log.rb_other, dtype=np.int64).copy(),
            range=np.asarray(log.rb_range, dtype=np.float64).copy(),
            bearing=np.asarray(log.rb_bearing, dtype=np.float64).copy(),
            pose=path[at].reshape(-1, 3),
        ),
        log_weight=float(ps.log_evidence),
        counts=ps.counts,
        sensor=log.header.sensor,
    )
