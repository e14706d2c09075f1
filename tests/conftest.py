"""Shared fixtures: simulated logs written once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from ccslam.logio import write_log
from ccslam.mapio import write_truth
from ccslam.scenario import load_scenario
from ccslam.sim import simulate


@pytest.fixture(scope="session")
def small_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``small-4robots`` simulated: ``robot-<id>.jsonl`` and ``truth.json`` in one folder."""
    out = tmp_path_factory.mktemp("small-4robots")
    sim = simulate(load_scenario("small-4robots"))
    for robot_log in sim.logs:
        write_log(out / f"robot-{robot_log.robot}.jsonl", robot_log)
    write_truth(out / "truth.json", sim.truth)
    return out
