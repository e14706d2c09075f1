"""The task JVM's settings on the single-node cluster: what each costs a map task.

Runs ``ccslam run --runner hadoop`` (by default the README's scenario with ``--particles
10 --tasks-per-robot 10``: 40 one-particle map tasks, so a run takes about a minute) once
per variant and round, the variants alternating within each round, and prints per run and
then as medians per variant: the wall time, the containers' CPU seconds (every AppMaster,
task JVM and Python process, as reaped by the NodeManager), and from the JobHistory
server, per job 1 map task: its ``CPU time spent`` counter (the task JVM from the task's
initialisation on, as Hadoop samples its process tree: not the JVM's start-up, not the
exited Python), its GC time, and the largest map task's peak physical memory. A variant
is a set of ``--jobconf`` settings for both jobs: a ``+FLAGS`` value is appended to this
cluster's value of that key (``mapred-site.xml``), a ``~FLAGS`` value takes those flags
out of it. ``base`` is today's settings, ``before`` the settings of before the task JVM
cut (docs/hadoop.md, "The task JVM"). The maps' bytes of every run are compared: a
setting must not change them.

    hadoop/cluster up
    .venv/bin/python benchmarks/bench_hadoop_tuning.py --variants before base --rounds 3
    .venv/bin/python benchmarks/bench_hadoop_tuning.py --variants base xint --rounds 2 \\
        -- --tasks-per-robot 25 --particles 25

Arguments after ``--`` replace the default ``ccslam run`` arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import bench_hadoop as bh

MAP_OPTS = "mapreduce.map.java.opts"
JVM_LOGS = Path("/tmp/ccslam-jvm-logs")  # the classlog and gclog variants' files

#: name -> the job settings it changes (a value starting with "+" is appended to the site's)
VARIANTS: dict[str, dict[str, str]] = {
    "base": {},
    "before": {
        "mapreduce.task.io.sort.mb": "100",
        MAP_OPTS: "~-Xms48m -Xmn16m -XX:+UnlockDiagnosticVMOptions -XX:ArchiveRelocationMode=0",
    },
    "sortmb": {"mapreduce.task.io.sort.mb": "1"},
    "perfdata": {MAP_OPTS: "+-XX:-UsePerfData"},
    "loglevel": {"mapreduce.map.log.level": "WARN"},
    "smallheap": {MAP_OPTS: "+-Xms48m -Xmn16m"},
    "xint": {MAP_OPTS: "+-Xint"},
    "noreloc": {MAP_OPTS: "+-XX:+UnlockDiagnosticVMOptions -XX:ArchiveRelocationMode=0"},
    "limit3": {"mapreduce.job.running.map.limit": "3"},
    "limit2": {"mapreduce.job.running.map.limit": "2"},
    # not settings: each task JVM logs its classes (and where from) or its collections
    "classlog": {MAP_OPTS: f"+-Xlog:class+load=info,cds=info:file={JVM_LOGS}/class-%p.log"},
    "gclog": {MAP_OPTS: f"+-Xlog:gc*=info:file={JVM_LOGS}/gc-%p.log"},
}
DEFAULT_RUN = ["--particles", "10", "--tasks-per-robot", "10"]


def site_value(key: str) -> str:
    """This cluster's value of ``key`` in its ``mapred-site.xml`` ('' if unset)."""
    root = ET.parse(bh.HH / "etc/hadoop/mapred-site.xml").getroot()
    return next((p.findtext("value") or "" for p in root if p.findtext("name") == key), "")


def jobconf_args(names: list[str]) -> list[str]:
    """The ``--jobconf`` switches of the variants ``names`` combined (``a+b``)."""
    conf: dict[str, str] = {}
    for name in names:
        for key, value in VARIANTS[name].items():
            now, flags = conf.get(key) or site_value(key), value[1:].split()
            if value.startswith("+"):
                conf[key] = " ".join([*now.split(), *flags])
            elif value.startswith("~"):
                conf[key] = " ".join(f for f in now.split() if f not in flags)
            else:
                conf[key] = value
    return [a for kv in conf.items() for a in ("--jobconf", "=".join(kv))]


def map_counters(app_id: str) -> dict[str, float]:
    """Job 1's map-side counters from the JobHistory server: CPU and GC ms summed over
    its map tasks, their peak physical memory (bytes, the largest task's), their count."""
    job_id = app_id.replace("application_", "job_")
    groups = bh._get(f"{bh.JHS}/{job_id}/counters")["jobCounters"]["counterGroup"]
    found = {c["name"]: c["mapCounterValue"] for g in groups for c in bh._listed(g["counter"])}
    return {
        "cpu_ms": found["CPU_MILLISECONDS"],
        "gc_ms": found["GC_TIME_MILLIS"],
        "peak_bytes": found.get("MAP_PHYSICAL_MEMORY_BYTES_MAX", 0),
        "maps": len(bh.job_figures(app_id)["maps"]),
    }


def one_variant(label: str, names: list[str], tmp: Path, run_args: list[str]) -> dict[str, Any]:
    """One run with the variant's settings; its figures."""
    figs = bh.one_run(label, None, tmp, run_args, switches=jobconf_args(names))
    job1 = json.loads((tmp / f"out-{label}" / "run.json").read_text())["jobs"][0]
    counters = map_counters(job1["application_ids"][0])
    figs["task_cpu"] = counters["cpu_ms"] / 1000.0 / counters["maps"]
    figs["task_gc"] = counters["gc_ms"] / 1000.0 / counters["maps"]
    figs["peak_mb"] = counters["peak_bytes"] / 2**20
    print(
        f"  {label}: map task cpu {figs['task_cpu']:.3f} s, gc {figs['task_gc']:.3f} s, "
        f"peak {figs['peak_mb']:.0f} MB ({counters['maps']} maps)",
        flush=True,
    )
    return figs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument(
        "--variants",
        nargs="+",
        default=list(VARIANTS),
        help=f"names or a+b combinations of {', '.join(VARIANTS)} (default: each alone)",
    )
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("run_args", nargs="*", help="after --: 'ccslam run' arguments")
    args = ap.parse_args(argv)
    run_args = args.run_args or DEFAULT_RUN
    JVM_LOGS.mkdir(exist_ok=True)
    runs: dict[str, list[dict[str, Any]]] = {v: [] for v in args.variants}
    with tempfile.TemporaryDirectory(prefix="bench-hadoop-tuning-") as tmp_name:
        tmp = Path(tmp_name)
        for _ in range(args.rounds):
            for label in args.variants:
                runs[label].append(one_variant(label, label.split("+"), tmp, run_args))
    print("medians:")
    for label, figs in runs.items():
        med = bh.medians(figs)
        print(
            f"{label} ({len(figs)} runs): wall {med['wall']:.1f} s, containers "
            f"{med['containers']:.1f} CPU-s, map task cpu {med['task_cpu']:.3f} s, "
            f"gc {med['task_gc']:.3f} s, peak {med['peak_mb']:.0f} MB"
        )
    print(bh.bytes_verdict(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
