"""The landmark EKFs' measurement algebra: range and bearing of 2-D landmarks from poses.

Probabilistic Robotics (PR) table 13.3: each particle carries one 2-D EKF per landmark,
conditioned on its path. A landmark EKF is stored as the 5 numbers
``[x, y, sxx, sxy, syy]`` (mean and the covariance's upper triangle) along the last axis of
``lm (P, K, 5)``; poses are ``(P, 1)`` columns ``x, y, theta`` so that one call works on
the ``K`` observations of a group for all ``P`` particles at once. Here: the linearised
measurement (:func:`innovation`), the EKF update (:func:`ekf_update`), the likelihood of
observations at given poses (:func:`log_likelihood`) and the initialisation of new
landmarks by the inverse sensor model (:func:`new_landmarks`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ccslam.arrays import FloatArray
from ccslam.geometry import wrap_angle
from ccslam.schedule import Observations

LOG_2PI = math.log(2.0 * math.pi)

Pose = tuple[FloatArray, FloatArray, FloatArray]  # x, y, theta, each (P, 1)


class Innovation(NamedTuple):
    """Range-bearing measurement of landmarks (P, K) from poses, linearised (PR 13.3).

    ``h`` is ``H_m`` (the Jacobian wrt the landmark), ``e = H_m Sigma`` and
    ``s = H_m Sigma H_m^T + Q`` with determinant ``det``; ``res`` the innovation.
    """

    h11: FloatArray
    h12: FloatArray
    h21: FloatArray
    h22: FloatArray
    res_r: FloatArray
    res_b: FloatArray
    e11: FloatArray
    e12: FloatArray
    e21: FloatArray
    e22: FloatArray
    s11: FloatArray
    s12: FloatArray
    s22: FloatArray
    det: FloatArray


def _wrap(angle: FloatArray) -> FloatArray:
    """``wrap_angle(angle)``, short-cut when every angle is inside ``(-pi, pi)`` already.

    :func:`wrap_angle` returns such angles bit for bit, so the result is the same; the
    short cut saves its seven numpy calls in many steps (headings are unwrapped, so a
    residual falls outside once the robot's heading is past +-pi; then the cut costs two).
    """
    if bool((np.abs(angle) < np.pi).all()):
        return angle
    return wrap_angle(angle)


def innovation(
    lm: FloatArray, pose: Pose, obs: Observations, var_r: float, var_b: float
) -> Innovation:
    """Innovation of ``obs`` against landmark EKFs ``lm (P, K, 5)`` from poses ``(P, 1)``."""
    x, y, th = pose
    ddx = lm[..., 0] - x
    ddy = lm[..., 1] - y
    q = ddx * ddx + ddy * ddy
    r = np.sqrt(q)
    h11, h12 = ddx / r, ddy / r
    h21, h22 = -ddy / q, ddx / q
    res_r = obs.range - r
    res_b = _wrap(obs.bearing - np.arctan2(ddy, ddx) + th)
    a, b, c = lm[..., 2], lm[..., 3], lm[..., 4]
    e11, e12 = h11 * a + h12 * b, h11 * b + h12 * c
    e21, e22 = h21 * a + h22 * b, h21 * b + h22 * c
    s11 = e11 * h11 + e12 * h12 + var_r
    s12 = e11 * h21 + e12 * h22
    s22 = e21 * h21 + e22 * h22 + var_b
    det = s11 * s22 - s12 * s12
    return Innovation(h11, h12, h21, h22, res_r, res_b, e11, e12, e21, e22, s11, s12, s22, det)


def ekf_update(lm: FloatArray, inn: Innovation) -> FloatArray:
    """The landmark EKF update (PR 13.3 lines 15-17) of ``lm (P, K, 5)``; returns a new array.

    ``K = Sigma H^T S^-1``, ``mu += K res``, ``Sigma -= K H Sigma``.
    """
    i = inn
    k11 = (i.e11 * i.s22 - i.e21 * i.s12) / i.det
    k12 = (i.e21 * i.s11 - i.e11 * i.s12) / i.det
    k21 = (i.e12 * i.s22 - i.e22 * i.s12) / i.det
    k22 = (i.e22 * i.s11 - i.e12 * i.s12) / i.det
    out = np.empty(lm.shape)
    out[..., 0] = lm[..., 0] + k11 * i.res_r + k12 * i.res_b
    out[..., 1] = lm[..., 1] + k21 * i.res_r + k22 * i.res_b
    out[..., 2] = lm[..., 2] - (k11 * i.e11 + k12 * i.e21)
    out[..., 3] = lm[..., 3] - (k11 * i.e12 + k12 * i.e22)
    out[..., 4] = lm[..., 4] - (k21 * i.e12 + k22 * i.e22)
    return out


def log_likelihood(inn: Innovation) -> FloatArray:
    """``sum_k log N(res_k; 0, S_k)`` over the observations of a group, (P,)."""
    i = inn
    maha = (i.s22 * i.res_r**2 - 2.0 * i.s12 * i.res_r * i.res_b + i.s11 * i.res_b**2) / i.det
    k = i.det.shape[-1]
    total: FloatArray = (maha + np.log(i.det)).sum(axis=-1)
    out: FloatArray = -0.5 * total - k * LOG_2PI
    return out


def new_landmarks(pose: Pose, obs: Observations, var_r: float, var_b: float) -> FloatArray:
    """Landmark EKFs initialised from poses ``(P, 1)`` (PR 13.3 lines 21-23), (P, K, 5).

    The mean is the inverse sensor model; the covariance ``G Q G^T`` with ``G`` its
    Jacobian wrt range and bearing.
    """
    x, y, th = pose
    a = th + obs.bearing
    ca, sa = np.cos(a), np.sin(a)
    r = obs.range
    rb2 = r * r * var_b
    return np.stack(
        np.broadcast_arrays(
            x + r * ca,
            y + r * sa,
            ca * ca * var_r + sa * sa * rb2,
            ca * sa * (var_r - rb2),
            sa * sa * var_r + ca * ca * rb2,
        ),
        axis=-1,
    )
