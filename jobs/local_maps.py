"""Job 1: local maps. One map task per manifest line runs a FastSLAM 2.0 island; a
combiner and one reducer per robot keep the local map with the highest weight, and the
reducer smooths it by least squares over its robot's log (:mod:`ccslam.smoothing`).

Run through ``ccslam run`` (which writes the manifest and ships the logs); by hand::

    python jobs/local_maps.py -r inline --seed 0 --files robot-1.jsonl manifest.txt
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import replace
from typing import Any

from mrjob.job import MRJob
from mrjob.protocol import RawValueProtocol, StandardJSONProtocol

from ccslam import defaults
from ccslam.logio import read_log
from ccslam.mapio import candidate_from_dict, candidate_to_dict
from ccslam.pipeline import STATUS_DONE, best_candidate, parse_manifest_line, run_task
from ccslam.records import RobotLog
from ccslam.smoothing import smooth_local_map

Wire = dict[str, Any]


class LocalMapsJob(MRJob):
    """Manifest lines in; ``robot -> {"task", "local_map"}`` out, one line per robot."""

    INPUT_PROTOCOL = RawValueProtocol
    INTERNAL_PROTOCOL = StandardJSONProtocol
    OUTPUT_PROTOCOL = StandardJSONProtocol
    # On Hadoop every manifest line is its own map task, and the mapper is handed the
    # bare line (NLineInputFormat would otherwise prefix the byte offset as a key).
    HADOOP_INPUT_FORMAT = "org.apache.hadoop.mapred.lib.NLineInputFormat"
    JOBCONF = {  # noqa: RUF012 (mrjob reads it as a class attribute)
        "mapreduce.input.lineinputformat.linespermap": "1",
        "stream.map.input.ignoreKey": "true",
    }

    def configure_args(self) -> None:
        super().configure_args()
        self.add_passthru_arg("--seed", type=int, default=defaults.SEED)

    def mapper_init(self) -> None:
        self._logs: dict[str, RobotLog] = {}

    def mapper(self, _: None, line: str) -> Iterator[tuple[int, Wire]]:
        if not line.strip():
            return
        entry = parse_manifest_line(line)
        if entry.log not in self._logs:  # read once per task
            self._logs[entry.log] = read_log(entry.log)
            log = self._logs[entry.log]
            records = log.odom_t.size + log.lm_t.size + log.rb_t.size
            self.increment_counter("ccslam", "log records read", records)
        t0 = time.perf_counter()
        candidate = run_task(entry, self._logs[entry.log], seed=self.options.seed)
        self.increment_counter("ccslam", "filter ms", round(1000 * (time.perf_counter() - t0)))
        self.increment_counter("ccslam", "map tasks", 1)
        self.increment_counter("ccslam", "particles", entry.particles_per_task)
        resamplings = candidate.local_map.counts.get("resamplings", 0)
        self.increment_counter("ccslam", "resamplings", resamplings)
        self.set_status(f"{STATUS_DONE.decode()}robot {entry.robot} task {entry.task}")
        yield entry.robot, candidate_to_dict(candidate)

    def combiner(self, robot: int, candidates: Iterable[Wire]) -> Iterator[tuple[int, Wire]]:
        best = best_candidate(candidate_from_dict(c, f"robot {robot}") for c in candidates)
        yield robot, candidate_to_dict(best)

    def reducer(self, robot: int, candidates: Iterable[Wire]) -> Iterator[tuple[int, Wire]]:
        best = best_candidate(candidate_from_dict(c, f"robot {robot}") for c in candidates)
        smoothed, seconds = smooth_local_map(best.local_map, read_log(best.log))
        self.increment_counter("ccslam", "smoothing ms", round(1000 * seconds))
        if smoothed.refine is not None and not smoothed.refine.applied:
            self.increment_counter("ccslam", "local maps not smoothed", 1)
        self.increment_counter("ccslam", "local maps", 1)
        self.increment_counter("ccslam", "landmarks", len(smoothed.sig))
        yield robot, candidate_to_dict(replace(best, local_map=smoothed))


if __name__ == "__main__":
    LocalMapsJob.run()
