"""Logs at the edge of the format: what ``validate`` accepts, ``run`` handles.

Each test here is one finding of the robustness issue (docs/robustness.md, "Logs"): the
step grid grows with the records, not the span of time; values the arithmetic cannot carry
are refused by the log reader (``FILE:LINE: rule``), so ``validate`` and ``run`` agree.
"""

from __future__ import annotations

import numpy as np
from _edgelogs import make_log

from ccslam.schedule import build_schedule


def test_a_far_record_adds_steps_by_records_not_by_seconds() -> None:
    # 30 s of odometry at 10 Hz and one more record 1e6 s later: the old grid filled the
    # gap with a step per second (a million steps; at t = 1e9, 24 GB)
    odom_t = [*np.arange(0.0, 30.0, 0.1), 1e6]
    log = make_log(odom_t, [0.5] * len(odom_t), [0.1] * len(odom_t), lm=[(2.0, 1, 3.0, 0.1)])
    sch = build_schedule(log, 1.0)
    assert sch is not None
    assert sch.t.size < 50
    assert sch.t[-1] == 1e6
    assert np.all(np.isfinite(sch.dead_reckoning))
    assert np.all(np.isfinite(sch.chol))


def test_dense_odometry_keeps_a_step_per_second() -> None:
    # odometry at 10 Hz: the gaps between observations are filled evenly as before
    odom_t = np.arange(0.0, 10.0, 0.1)
    log = make_log(
        odom_t, np.full(odom_t.size, 0.5), np.zeros(odom_t.size), lm=[(0.0, 1, 3.0, 0.1)]
    )
    sch = build_schedule(log, 1.0)
    assert sch is not None
    assert np.allclose(sch.t, np.linspace(0.0, odom_t[-1], 11), rtol=0, atol=1e-12)


def test_sparse_odometry_has_a_step_at_each_record() -> None:
    # odometry every 5 s for 100 s, no observation between: each record has its own step
    odom_t = np.arange(0.0, 101.0, 5.0)
    log = make_log(
        odom_t, np.full(odom_t.size, 0.5), np.zeros(odom_t.size), lm=[(0.0, 1, 3.0, 0.1)]
    )
    sch = build_schedule(log, 1.0)
    assert sch is not None
    assert np.array_equal(sch.t, odom_t)
