"""The Hadoop infrastructure: the compose file and the single-node cluster of hadoop/cluster.

The compose test needs Debian's ``docker-compose`` (no Docker engine: ``config`` only parses).
The ``hadoop`` test needs ``hadoop/cluster up``. Either missing fails under CI=true and skips
otherwise.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest
import yaml
from _env import REPO, require

CLUSTER = REPO / "hadoop" / "cluster"
CONFIG_ENV = REPO / "hadoop" / "config.env"
COMPOSE_FILE = REPO / "docker-compose.hadoop.yml"
HADOOP_SERVICES = {"namenode", "datanode", "resourcemanager", "nodemanager", "historyserver"}
SCALABLE = ("datanode", "nodemanager")


def _shared_config() -> dict[str, str]:
    """``FILE.XML_name`` -> value of every setting in hadoop/config.env."""
    out = {}
    for line in CONFIG_ENV.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            key, value = line.split("=", 1)
            out[key] = value
    return out


@pytest.fixture(scope="module")
def compose_config() -> dict[str, Any]:
    exe = shutil.which("docker-compose")
    if exe is None:
        require("docker-compose not installed (apt-get install -y docker-compose)")
    proc = subprocess.run(
        [exe, "-f", str(COMPOSE_FILE), "config"],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, f"docker-compose config rejected the file:\n{proc.stderr}"
    config = yaml.safe_load(proc.stdout)
    assert isinstance(config, dict)
    return config


def test_compose_has_the_cluster_and_a_client(compose_config: dict[str, Any]) -> None:
    assert set(compose_config["services"]) == HADOOP_SERVICES | {"client"}


@pytest.mark.parametrize("service", SCALABLE)
def test_compose_scalable_services_pin_no_name_or_host_port(
    compose_config: dict[str, Any], service: str
) -> None:
    spec = compose_config["services"][service]
    assert "container_name" not in spec
    assert "hostname" not in spec
    for port in spec.get("ports", []):
        published = port.get("published") if isinstance(port, dict) else str(port).split(":")[:-1]
        assert not published, f"{service} publishes a fixed host port: {port}"


def test_compose_services_use_the_shared_config_values(compose_config: dict[str, Any]) -> None:
    shared = _shared_config()
    assert len(shared) > 20
    for name in HADOOP_SERVICES | {"client"}:
        env = compose_config["services"][name]["environment"]
        differing = {k: (v, env.get(k)) for k, v in shared.items() if env.get(k) != v}
        assert not differing, f"{name}: values differ from hadoop/config.env: {differing}"


# --- the running single-node cluster ----------------------------------------------------


def _site_values(conf_dir: Path) -> dict[str, str]:
    out = {}
    for xml in conf_dir.glob("*.xml"):
        file_key = xml.stem.upper() + ".XML"
        for prop in ET.parse(xml).getroot().iter("property"):
            out[f"{file_key}_{prop.findtext('name')}"] = prop.findtext("value") or ""
    return out


@pytest.mark.hadoop
def test_single_node_config_uses_the_shared_values(cluster_env: dict[str, str]) -> None:
    written = _site_values(Path(cluster_env["HADOOP_CONF_DIR"]))
    for key, value in _shared_config().items():
        # hadoop/cluster appends JVM options (C1, serial GC, --add-opens) to the heap setting
        assert written[key] == value or (
            key.endswith(("java.opts", "command-opts")) and written[key].startswith(value + " ")
        ), f"{key}: {written.get(key)!r} != {value!r}"


@pytest.mark.hadoop
def test_streaming_smoke_job_runs_on_yarn(cluster_env: dict[str, str]) -> None:
    hadoop = cluster_env["CCSLAM_HADOOP_BIN"]
    work = f"/tmp/ccslam-test/{uuid.uuid4().hex}"

    def fs(*args: str, stdin: str | None = None) -> str:
        proc = subprocess.run(
            [hadoop, "fs", *args],
            input=stdin,
            capture_output=True,
            text=True,
            env=cluster_env,
            check=False,
            timeout=120,
        )
        assert proc.returncode == 0, f"hadoop fs {' '.join(args)}:\n{proc.stderr}"
        return proc.stdout

    fs("-mkdir", "-p", work)
    try:
        fs("-put", "-", f"{work}/in.txt", stdin="alpha\nbeta\ngamma\n")
        job = subprocess.run(
            [
                hadoop,
                "jar",
                cluster_env["CCSLAM_HADOOP_STREAMING_JAR"],
                "-D",
                "mapreduce.job.reduces=1",
                "-input",
                f"{work}/in.txt",
                "-output",
                f"{work}/out",
                "-mapper",
                "cat",
                "-reducer",
                "wc -l",
            ],
            capture_output=True,
            text=True,
            env=cluster_env,
            check=False,
            timeout=600,
        )
        assert job.returncode == 0, job.stderr[-4000:]
        assert re.search(r"Submitted application application_\d+_\d+", job.stderr)
        assert "job_local" not in job.stderr
        assert re.search(r"Launched map tasks=\d+", job.stderr), "no counters on stderr"
        assert fs("-cat", f"{work}/out/part-*").split() == ["3"]
    finally:
        fs("-rm", "-r", "-f", "-skipTrash", work)


@pytest.mark.hadoop
def test_every_jvm_maps_the_class_data_sharing_archive(cluster_env: dict[str, str]) -> None:
    # With -Xshare:on a JVM that cannot map hadoop/cluster's archive (its class path does not
    # start with the archive's, a jar changed, another JDK) fails, instead of silently
    # loading every class itself as it would by default.
    hadoop = cluster_env["CCSLAM_HADOOP_BIN"]
    strict = {**cluster_env, "HADOOP_OPTS": "-Xshare:on"}

    def run(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [hadoop, *args],
            input=stdin,
            capture_output=True,
            text=True,
            env=strict,
            check=False,
            timeout=600,
        )

    version = run("version")
    assert version.returncode == 0, f"the client JVM cannot map the archive:\n{version.stderr}"
    assert version.stdout.splitlines()[0] == "Hadoop 3.5.0"
    site = _site_values(Path(cluster_env["HADOOP_CONF_DIR"]))
    opts = [
        f"-D{key}={site[f'MAPRED-SITE.XML_{key}']} -Xshare:on"
        for key in (
            "yarn.app.mapreduce.am.command-opts",
            "mapreduce.map.java.opts",
            "mapreduce.reduce.java.opts",
        )
    ]
    work = f"/tmp/ccslam-test/{uuid.uuid4().hex}"
    assert run("fs", "-mkdir", "-p", work).returncode == 0
    try:
        assert run("fs", "-put", "-", f"{work}/in.txt", stdin="alpha\nbeta\n").returncode == 0
        job = run(
            "jar",
            cluster_env["CCSLAM_HADOOP_STREAMING_JAR"],
            *opts,
            "-D",
            "mapreduce.job.reduces=1",
            "-input",
            f"{work}/in.txt",
            "-output",
            f"{work}/out",
            "-mapper",
            "cat",
            "-reducer",
            "wc -l",
        )
        assert job.returncode == 0, (
            "an AppMaster or task JVM could not map the archive (its class path must start "
            f"with the archive's):\n{job.stderr[-4000:]}"
        )
        assert run("fs", "-cat", f"{work}/out/part-*").stdout.split() == ["2"]
    finally:
        run("fs", "-rm", "-r", "-f", "-skipTrash", work)
