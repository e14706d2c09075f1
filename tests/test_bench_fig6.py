"""The Fig. 6 benchmark's model fit, projection and tables, on made-up measurements."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import bench_fig6


def _row(scenario: str, runner: str, split: str, **figures: float) -> dict[str, Any]:
    base = {"load_before": 1.0, "load_after": 2.0, "cpu": 1.0, "planned": 4, "launched": 4}
    return {"scenario": scenario, "runner": runner, "split": split, **base, **figures}


# Made up so that every constant of the model is known: client 30 s, job 1 outside its map
# phase 50 s, job 2 20 s, a container's time besides the filter 6 s, the filter twice as
# slow in a container as alone.
ISLANDS = {
    "grid100-1robot": {"1": {"100x1": 0.4, "4x25": 1.0}},
    "grid100-4robots": {
        "1": {"100x1": 0.2, "4x25": 0.5},
        "2": {"100x1": 0.1, "4x25": 0.3},
    },
}
HADOOP = [
    _row(
        "grid100-1robot",
        "hadoop",
        "100x1",
        launched=100,
        filter_s=80.0,
        task_median=6.8,
        wall=300.0,
        job1=250.0,
        job2=20.0,
        map_phase=200.0,
    ),
    _row(
        "grid100-4robots",
        "hadoop",
        "100x1",
        launched=400,
        filter_s=160.0,
        task_median=6.4,
        wall=900.0,
        job1=850.0,
        job2=20.0,
        map_phase=800.0,
    ),
    _row(
        "grid100-4robots",
        "hadoop",
        "4x25",
        launched=16,
        filter_s=16.0,
        task_median=7.0,
        wall=120.0,
        job1=70.0,
        job2=20.0,
        map_phase=20.0,
    ),
]
LOCAL = [
    _row(
        "grid100-1robot", "local-2", "100x1", wall=50.0, cpu=4.0, job1=40.0, job2=5.0, filter_s=3.0
    ),
    _row(
        "grid100-4robots", "local-2", "100x1", wall=20.0, cpu=2.0, job1=15.0, job2=3.0, filter_s=2.0
    ),
]


def test_the_fit_recovers_the_constants_the_runs_were_made_from() -> None:
    model = bench_fig6.fit_model(HADOOP + LOCAL, ISLANDS, slots=4)
    assert model.o_client == pytest.approx(30.0)
    assert model.o_job1 == pytest.approx(50.0)
    assert model.o_job2 == pytest.approx(20.0)
    assert model.c == pytest.approx(6.0)
    assert model.k == pytest.approx(2.0)
    assert model.overhead == pytest.approx(100.0)


def test_projection_counts_whole_waves_of_slots_times_nodes() -> None:
    model = bench_fig6.Model(o_client=30, o_job1=50, o_job2=20, c=6.0, k=2.0, slots=4)
    # 400 containers on 8 nodes of 4 slots: 13 waves (12.5 rounded up)
    assert bench_fig6.project(model, 8, 400, 0.2) == pytest.approx(100 + 13 * 6.4)
    assert bench_fig6.project(model, 1, 4, 1.0) == pytest.approx(100 + 1 * 8.0)
    assert bench_fig6.project(model, 1, 5, 1.0) == pytest.approx(100 + 2 * 8.0)


def test_without_a_hadoop_run_there_is_nothing_to_fit() -> None:
    with pytest.raises(SystemExit, match="no Hadoop case"):
        bench_fig6.fit_model(LOCAL, ISLANDS, slots=4)


def test_change_says_less_or_more() -> None:
    assert bench_fig6.change(40.0, 100.0) == "60.0% less"
    assert bench_fig6.change(5.2, 100.0) == "94.8% less"
    assert bench_fig6.change(133.0, 100.0) == "33.0% more"


def test_the_measured_table_has_a_cell_per_heading_and_the_hadoop_figures() -> None:
    row = {**HADOOP[0], "am_startup": 3.25, "containers_cpu": 190.0, "yarn_before": 1}
    lines = bench_fig6.measured_table([row, LOCAL[0]]).splitlines()
    widths = {line.count("|") for line in lines}
    assert widths == {17}  # 16 columns in every line
    assert (
        "| grid100-1robot | hadoop | 1 node: 4 map slots, 2 cores | 100x1 | 4 / 100 |" in lines[2]
    )
    assert "| 6.8 | 200.0 | 3.2 | 190.0 | 1 |" in lines[2]
    assert lines[3].endswith("|  |  |  |  |  |")  # no Hadoop figures for a local run


def test_the_robots_claim_compares_the_slowest_island_of_four_with_the_one() -> None:
    model = bench_fig6.fit_model(HADOOP, ISLANDS, slots=4)
    rows = {(c[0], c[2]): c for c in bench_fig6.robots_claim(model, HADOOP + LOCAL, ISLANDS)}
    measured = rows[("measured wall, local-2 (2 workers)", "100x1")]
    assert measured[3:] == ["20.00", "50.00", "60.0% less"]
    assert rows[("measured cpu, local-2 (2 workers)", "100x1")][3:] == [
        "2.00",
        "4.00",
        "50.0% less",
    ]
    alone = rows[("islands alone, side by side (slowest one)", "100x1")]
    assert alone[3:] == ["0.20", "0.40", "50.0% less"]
    # 8 nodes: 400 containers in 13 waves against 100 in 4, each 6 + 2 f seconds
    eight = rows[("model, 8 nodes", "100x1")]
    assert eight[3:5] == [f"{100 + 13 * 6.4:.2f}", f"{100 + 4 * 6.8:.2f}"]
    # every container of the four robots in one wave: 100 nodes of 4 slots
    one_wave = rows[("model, 100 nodes: every container of the 4 robots in one wave", "100x1")]
    assert one_wave[3:5] == [f"{100 + 6.4:.2f}", f"{100 + 6.8:.2f}"]


def test_the_model_table_sets_the_measured_single_node_beside_the_model() -> None:
    model = bench_fig6.fit_model(HADOOP, ISLANDS, slots=4)
    lines = bench_fig6.model_table(model, HADOOP, ISLANDS).splitlines()
    four = next(line for line in lines if line.startswith("| grid100-4robots | 100x1 |"))
    cells = [c.strip() for c in four.strip("|").split("|")]
    assert cells[2:5] == ["400", "0.200", "100 / 34 / 13"]
    assert cells[5:7] == [f"{100 + 100 * 6.4:.1f}", "900.0"]
    island = next(line for line in lines if line.startswith("| grid100-1robot | 4x25 |"))
    assert "| not run |" in island


def test_write_section_adds_the_section_once_and_then_replaces_only_its_block(
    tmp_path: Path,
) -> None:
    doc = tmp_path / "results.md"
    doc.write_text("# Results\n\nearlier text\n")
    bench_fig6.write_section(doc, "first table")
    bench_fig6.write_section(doc, "second table")
    text = doc.read_text()
    assert text.count(bench_fig6.HEADING) == 1
    assert "first table" not in text
    assert "second table" in text
    doc.write_text(text + "\nnotes written by hand\n")
    bench_fig6.write_section(doc, "third table")
    text = doc.read_text()
    assert text.startswith("# Results\n\nearlier text\n")
    assert "third table" in text
    assert text.endswith("notes written by hand\n")
