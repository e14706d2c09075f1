"""Job 1 split into map tasks of any size gives the bytes of its lines run one by one."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from ccslam.driver import RunConfig, run_pipeline, write_outputs
from ccslam.logio import read_log
from ccslam.mapio import local_map_to_dict, write_local_map
from ccslam.pipeline import best_candidate, manifest_lines, parse_manifest_line, run_task

ROBOTS = (1, 2, 3, 4)
MAP_NAMES = ["global_map.json", *(f"local_maps/robot-{r}.json" for r in ROBOTS)]


def _run(logs: Path, out: Path, runner: str, tasks: int, *extra: str) -> int:
    """``ccslam run`` through the driver; returns how many map tasks ran manifest lines."""
    cfg = RunConfig(
        logs=(str(logs),),
        runner=runner,
        particles=4,
        tasks_per_robot=tasks,
        seed=3,
        extra_args=extra,
    )
    with tempfile.TemporaryDirectory() as work:
        result = run_pipeline(cfg, Path(work))
    write_outputs(out, cfg, result, scenario=None)
    buckets = [c.get("ccslam peak RSS", {}) for c in result.jobs[0].counters]
    return sum(sum(b.values()) for b in buckets)  # one count per map task that ran lines


def _line_by_line(logs: Path, out: Path, tasks: int) -> None:
    """Every manifest line as its own task (a batch of one); the best per robot."""
    names = {r: f"robot-{r}.jsonl" for r in ROBOTS}
    robot_logs = {name: read_log(logs / name) for name in names.values()}
    entries = [
        parse_manifest_line(line)
        for line in manifest_lines(names, particles=4, tasks_per_robot=tasks)
    ]
    (out / "local_maps").mkdir(parents=True)
    for robot in ROBOTS:
        mine = [e for e in entries if e.robot == robot]
        best = best_candidate(run_task(e, robot_logs[e.log], seed=3) for e in mine)
        write_local_map(out / "local_maps" / f"robot-{robot}.json", best.local_map)


@pytest.mark.slow
@pytest.mark.parametrize("tasks", [1, 2, 4])
def test_every_split_gives_the_same_bytes(small_logs: Path, tmp_path: Path, tasks: int) -> None:
    splits = {
        "inline": _run(small_logs, tmp_path / "inline", "inline", tasks),
        "inline-1": _run(small_logs, tmp_path / "inline-1", "inline", tasks, "--num-cores", "1"),
        "local": _run(small_logs, tmp_path / "local", "local", tasks),
    }
    _line_by_line(small_logs, tmp_path / "lines", tasks)
    # mrjob splits the manifest into 2 x cores map tasks (at most one per line)
    assert splits["inline-1"] == min(2, 4 * tasks)
    assert splits["inline"] > splits["inline-1"]
    for name in MAP_NAMES:
        want = (tmp_path / "inline" / name).read_bytes()
        assert (tmp_path / "inline-1" / name).read_bytes() == want, name
        assert (tmp_path / "local" / name).read_bytes() == want, name
        if name.startswith("local_maps"):
            assert (tmp_path / "lines" / name).read_bytes() == want, name


def test_a_local_map_says_nothing_of_its_task(small_logs: Path) -> None:
    # what depends on the split (the task's memory, its time) stays out of the map's bytes
    log = read_log(small_logs / "robot-1.jsonl")
    entry = parse_manifest_line(
        manifest_lines({1: "robot-1.jsonl"}, particles=1, tasks_per_robot=1)[0]
    )
    doc = local_map_to_dict(run_task(entry, log, seed=0).local_map)
    assert set(doc["counts"]) == {
        "steps",
        "observation_steps",
        "observations",
        "landmarks",
        "resamplings",
        "particles",
        "gated",
    }
