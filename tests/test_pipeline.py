"""The pure parts of the jobs: the manifest and the choice of a robot's local map."""

from __future__ import annotations

import itertools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _mapfactory import make_map

from ccslam.errors import PipelineError
from ccslam.logio import read_log
from ccslam.mapio import candidate_from_dict, candidate_to_dict
from ccslam.pipeline import (
    JOB_GLOBAL_MAP,
    JOB_LOCAL_MAPS,
    ManifestEntry,
    best_candidate,
    job2_lines,
    manifest_lines,
    parse_job2_line,
    parse_manifest_line,
    peak_rss_bucket,
    peak_rss_kb,
    run_task,
    run_tasks,
    task_rng,
)
from ccslam.records import Candidate


def test_manifest_has_one_line_per_task_and_parses_back() -> None:
    lines = manifest_lines(
        {2: "robot-2.jsonl", 1: "robot-1.jsonl.gz"}, particles=100, tasks_per_robot=20
    )
    assert len(lines) == 40
    entries = [parse_manifest_line(line) for line in lines]
    assert entries[0] == ManifestEntry(1, 0, 5, "robot-1.jsonl.gz")
    assert entries[-1] == ManifestEntry(2, 19, 5, "robot-2.jsonl")
    assert {(e.robot, e.task) for e in entries} == {(r, t) for r in (1, 2) for t in range(20)}


@pytest.mark.parametrize(("particles", "tasks"), [(100, 0), (10, 20), (100, 30)])
def test_manifest_refuses_uneven_splits(particles: int, tasks: int) -> None:
    with pytest.raises(PipelineError, match="tasks-per-robot"):
        manifest_lines({1: "a"}, particles=particles, tasks_per_robot=tasks)


@pytest.mark.parametrize(
    "line",
    [
        "not json",
        "[1, 2]",
        '{"robot": 1, "task": 0, "particles_per_task": 1}',
        '{"robot": 1, "task": 0, "particles_per_task": 1, "seed": 0, "log": "a"}',
        '{"robot": 0, "task": 0, "particles_per_task": 1, "log": "a"}',
        '{"robot": 1, "task": -1, "particles_per_task": 1, "log": "a"}',
        '{"robot": true, "task": 0, "particles_per_task": 1, "log": "a"}',
        '{"robot": 1, "task": 0, "particles_per_task": 0, "log": "a"}',
        '{"robot": 1, "task": 0, "particles_per_task": 1, "log": 7}',
    ],
)
def test_bad_manifest_lines_are_refused(line: str) -> None:
    with pytest.raises(PipelineError, match="manifest"):
        parse_manifest_line(line)


def _cand(task: int, w: float, robot: int = 2) -> Candidate:
    sig = np.arange(1, 4)
    local = make_map(robot, sig, np.ones((3, 2)) * sig[:, None], np.tile(np.eye(2), (3, 1, 1)))
    return Candidate(task, replace(local, log_weight=w))


def test_best_candidate_is_order_independent_and_breaks_ties_by_task() -> None:
    cands = [_cand(3, -10.0), _cand(1, -5.0), _cand(2, -5.0), _cand(0, -20.0)]
    for perm in itertools.permutations(cands):
        assert best_candidate(perm).task == 1
    # a combiner's output fed to the reducer gives the same answer
    assert best_candidate([best_candidate(cands[:2]), best_candidate(cands[2:])]).task == 1


def test_candidates_of_two_robots_are_never_compared() -> None:
    with pytest.raises(PipelineError, match="robots 2 and 3"):
        best_candidate([_cand(0, -1.0), _cand(1, -2.0, robot=3)])


def test_a_candidate_round_trips_through_its_wire_format() -> None:
    c = _cand(7, -12.5)
    back = candidate_from_dict(json.loads(json.dumps(candidate_to_dict(c))))
    assert back.task == 7
    assert back.log_weight == -12.5
    assert candidate_to_dict(back) == candidate_to_dict(c)


def test_job2_has_one_line_per_follower_or_the_master_s_alone() -> None:
    assert [parse_job2_line(x) for x in job2_lines([3, 1, 4, 2], master=1)] == [2, 3, 4]
    assert [parse_job2_line(x) for x in job2_lines([2], master=2)] == [2]
    for bad in ("nope", "[2]", '{"robot": 0}', '{"robot": 2, "x": 1}', '{"robot": "2"}'):
        with pytest.raises(PipelineError, match="job 2 input line"):
            parse_job2_line(bad)


def test_best_candidate_of_nothing_is_an_error() -> None:
    with pytest.raises(PipelineError):
        best_candidate([])


def test_task_rng_depends_on_every_id_only() -> None:
    a = task_rng(0, JOB_LOCAL_MAPS, 2, 3).random(3)
    assert (a == task_rng(0, JOB_LOCAL_MAPS, 2, 3).random(3)).all()
    assert not (a == task_rng(0, JOB_LOCAL_MAPS, 3, 2).random(3)).all()
    assert not (a == task_rng(1, JOB_LOCAL_MAPS, 2, 3).random(3)).all()
    # job 1's (robot 2, task 3) and job 2's (target 2, source 3) draw different streams
    assert not (a == task_rng(0, JOB_GLOBAL_MAP, 2, 3).random(3)).all()
    with pytest.raises(PipelineError, match="job tag"):
        task_rng(0, 7, 2, 3)


def test_run_tasks_gives_each_line_what_it_gives_alone(small_logs: Path) -> None:
    logs = {f"robot-{r}.jsonl": read_log(small_logs / f"robot-{r}.jsonl") for r in (1, 2)}
    lines = [  # two robots, two island sizes, interleaved: three groups
        ManifestEntry(1, 0, 2, "robot-1.jsonl"),
        ManifestEntry(2, 5, 2, "robot-2.jsonl"),
        ManifestEntry(1, 1, 3, "robot-1.jsonl"),
        ManifestEntry(1, 2, 2, "robot-1.jsonl"),
        ManifestEntry(2, 6, 2, "robot-2.jsonl"),
    ]
    out = list(run_tasks(lines, logs, seed=5))
    assert sorted((e.robot, e.task) for e, _ in out) == sorted((e.robot, e.task) for e in lines)
    for entry, candidate in out:
        alone = run_task(entry, logs[entry.log], seed=5)
        assert candidate.task == entry.task
        assert candidate_to_dict(candidate) == candidate_to_dict(alone)


def test_run_tasks_refuses_a_line_whose_log_is_another_robot_s(small_logs: Path) -> None:
    logs = {"robot-1.jsonl": read_log(small_logs / "robot-1.jsonl")}
    with pytest.raises(PipelineError, match="manifest says robot 2"):
        list(run_tasks([ManifestEntry(2, 0, 1, "robot-1.jsonl")], logs, seed=0))


def test_peak_rss_counter_names_a_bucket() -> None:
    assert peak_rss_kb() > 1000
    assert peak_rss_bucket(60 * 1024) == "map tasks <= 64 MiB"
    assert peak_rss_bucket(64 * 1024 + 1) == "map tasks <= 128 MiB"
    assert peak_rss_bucket(10**8) == "map tasks > 2048 MiB"
