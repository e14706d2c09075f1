"""The structure the project keeps: one concern per module, small functions, one place
for each concept of the paper and of the formats."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from _env import REPO

MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80  # from ``def`` to the last line, docstring included

#: the one module for each concept of the paper and of docs/formats.md
CONCEPTS = {
    "SE(2) and its covariances (eqs. 1-2)": "ccslam/geometry.py",
    "sensor logs (ccslam-log)": "ccslam/logio.py",
    "maps, truth and wire records": "ccslam/mapio.py",
    "FastSLAM 2.0 filter": "ccslam/fastslam2.py",
    "resampling and weights": "ccslam/resampling.py",
    "RANSAC (eqs. 3-6)": "ccslam/ransac.py",
    "rendezvous (eqs. 7-9)": "ccslam/rendezvous.py",
    "overlap and the choice (Fig. 3)": "ccslam/align.py",
    "placement through the alignment graph": "ccslam/placement.py",
    "merge (eqs. 10-11)": "ccslam/merge.py",
    "what the jobs compute": "ccslam/pipeline.py",
    "job 1": "jobs/local_maps.py",
    "job 2": "jobs/global_map.py",
    "FastSLAM 2.0's schedule of steps": "ccslam/schedule.py",
    "FastSLAM 2.0's improved proposal": "ccslam/proposal.py",
    "landmark EKFs": "ccslam/landmark_ekf.py",
    "scores against the truth": "ccslam/metrics.py",
    "output folders": "ccslam/outputs.py",
    "driver": "ccslam/driver.py",
    "command line": "ccslam/cli.py",
}


def _sources() -> list[Path]:
    return sorted([*(REPO / "ccslam").rglob("*.py"), *(REPO / "jobs").rglob("*.py")])


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(REPO)))
def test_modules_and_functions_stay_small(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.count("\n") <= MAX_MODULE_LINES, f"{path.name}: over {MAX_MODULE_LINES} lines"
    long = [
        f"{node.name} ({node.end_lineno - node.lineno + 1} lines, line {node.lineno})"
        for node in ast.walk(ast.parse(text))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno is not None
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert not long, f"{path.name}: functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_each_concept_has_its_module_and_the_readme_names_it() -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    for concept, module in CONCEPTS.items():
        assert (REPO / module).is_file(), f"{concept}: {module} is missing"
        assert f"`{Path(module).stem}`" in readme, f"README's layout does not name {module}"
