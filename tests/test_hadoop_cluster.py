"""The Hadoop infrastructure: the compose file and the single-node cluster of hadoop/cluster.

The compose tests need Debian's ``docker-compose`` (no Docker engine: ``config`` only parses);
missing, they fail under CI=true and skip otherwise. They write each service's configuration
with the compose cluster's start script and the single node's with ``hadoop/cluster config``
(neither starts a daemon). The image's Debian packages are looked up with ``apt-cache`` when
this machine runs the image's Debian release, else that test skips. The ``hadoop`` tests need
``hadoop/cluster up``.
"""

from __future__ import annotations

import os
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
START = REPO / "hadoop" / "docker" / "start"
CONFIG_ENV = REPO / "hadoop" / "config.env"
COMPOSE_ENV = REPO / "hadoop" / "docker" / "compose.env"
DOCKERFILE = REPO / "hadoop" / "docker" / "Dockerfile"
POM = REPO / "hadoop" / "pom.xml"
COMPOSE_FILE = REPO / "docker-compose.hadoop.yml"
HADOOP_SERVICES = {"namenode", "datanode", "resourcemanager", "nodemanager", "historyserver"}
SCALABLE = ("datanode", "nodemanager")


def _shared_config(path: Path = CONFIG_ENV) -> dict[str, str]:
    """``FILE.XML_name`` -> value of every setting in hadoop/config.env (or ``path``)."""
    out = {}
    for line in path.read_text().splitlines():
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


def _site_values(conf_dir: Path) -> dict[str, str]:
    out = {}
    for xml in conf_dir.glob("*.xml"):
        file_key = xml.stem.upper() + ".XML"
        for prop in ET.parse(xml).getroot().iter("property"):
            out[f"{file_key}_{prop.findtext('name')}"] = prop.findtext("value") or ""
    return out


def _bare_env(tmp: Path, **variables: str) -> dict[str, str]:
    """A near-empty environment, as a container starts with: no FILE.XML_ variable of ours."""
    return {"PATH": os.environ["PATH"], "HOME": str(tmp), **variables}


def _run(cmd: list[str], env: dict[str, str]) -> None:
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False, timeout=60)
    assert proc.returncode == 0, f"{' '.join(cmd)}:\n{proc.stderr}"


def _placeheld(values: dict[str, str], places: dict[str, str]) -> dict[str, str]:
    """``values`` with each path in ``places`` (longest first) replaced by its placeholder."""
    out = {}
    for key, value in values.items():
        held = value
        for path in sorted(places, key=len, reverse=True):
            held = held.replace(path, places[path])
        out[key] = held
    return out


def _compose_site(service_env: dict[str, str], tmp: Path) -> dict[str, str]:
    """The configuration hadoop/docker/start writes for a service with this environment."""
    home, data = tmp / "compose-home", tmp / "compose-data"
    env = _bare_env(tmp, HADOOP_HOME=str(home), CCSLAM_HADOOP_DATA=str(data))
    _run([str(START), "config"], {**env, **service_env})
    places = {str(home): "<home>", str(data): "<data>", f"{data}/logs": "<logs>"}
    return _placeheld(_site_values(home / "etc" / "hadoop"), places)


def _single_node_site(tmp: Path) -> dict[str, str]:
    """The configuration ``hadoop/cluster config`` writes (what ``up`` starts the daemons on)."""
    home, data = tmp / "single-home", tmp / "single-data"
    env = _bare_env(tmp, CCSLAM_HADOOP_HOME=str(home), CCSLAM_HADOOP_DATA=str(data))
    _run([str(CLUSTER), "config"], env)
    places = {str(home): "<home>", str(data): "<data>", f"{home}/logs": "<logs>"}
    return _placeheld(_site_values(home / "etc" / "hadoop"), places)


def test_compose_services_write_the_single_node_configuration(
    compose_config: dict[str, Any], tmp_path: Path
) -> None:
    """Every value is the single node's, but the hosts: compose.env's and the 127.0.0.1 ones."""
    docker_only = _shared_config(COMPOSE_ENV)
    for key, value in docker_only.items():  # compose.env names the services' hosts, no more
        assert re.search(r"\b(namenode|resourcemanager|historyserver)\b", value), key
    single = _single_node_site(tmp_path)
    host_keys = set(docker_only) | {k for k, v in single.items() if "127.0.0.1" in v}
    # single-host lines without 127.0.0.1: no safe-mode extension (docs), the shuffle port pinned
    host_keys |= {
        "HDFS-SITE.XML_dfs.namenode.safemode.extension",
        "MAPRED-SITE.XML_mapreduce.shuffle.port",
    }
    # the single node's class-data sharing (docs/hadoop.md, "Overhead cut"): its archive in the
    # AppMaster's and tasks' JVM options, the jars first on the containers' class path
    opts_keys = {
        "MAPRED-SITE.XML_yarn.app.mapreduce.am.command-opts",
        "MAPRED-SITE.XML_mapreduce.map.java.opts",
        "MAPRED-SITE.XML_mapreduce.reduce.java.opts",
    }
    host_keys |= opts_keys | {
        "YARN-SITE.XML_yarn.application.classpath",
        "MAPRED-SITE.XML_mapreduce.application.classpath",
        "MAPRED-SITE.XML_mapreduce.job.classloader",
    }
    # ... mapped at its dump address (hadoop/lib.sh's CDS_MAP; docs/hadoop.md, "The task JVM")
    archive = (
        " -XX:SharedArchiveFile=<home>/share/hadoop/cds/hadoop.jsa"
        " -XX:+UnlockDiagnosticVMOptions -XX:ArchiveRelocationMode=0"
    )
    assert len(single) > 50
    for name, spec in compose_config["services"].items():
        site = _compose_site({k: str(v) for k, v in spec["environment"].items()}, tmp_path / name)
        differing = {k for k in single.keys() | site.keys() if single.get(k) != site.get(k)}
        assert differing == host_keys, f"{name}: {sorted(differing ^ host_keys)}"
        for key in opts_keys:
            assert archive in single[key], key
            assert single[key].replace(archive, "") == site[key], f"{name}: {key}"
        for key in _shared_config(COMPOSE_ENV):
            assert site[key] == str(spec["environment"][key]), f"{name}: {key}"


def test_compose_and_single_node_write_the_same_log4j(tmp_path: Path) -> None:
    _compose_site({"HDFS-SITE.XML_dfs.replication": "1"}, tmp_path)
    _single_node_site(tmp_path)
    written = [
        (tmp_path / home / "etc" / "hadoop" / "log4j.properties").read_text()
        for home in ("compose-home", "single-home")
    ]
    assert written[0] == written[1]
    assert "System.err" in written[0]


def test_compose_start_refuses_an_environment_without_settings(tmp_path: Path) -> None:
    env = _bare_env(tmp_path, HADOOP_HOME=str(tmp_path), CCSLAM_HADOOP_DATA=str(tmp_path))
    proc = subprocess.run(
        [str(START), "config"], env=env, capture_output=True, text=True, check=False, timeout=60
    )
    assert proc.returncode != 0
    assert "no FILE.XML_name=value variable" in proc.stderr


def test_compose_builds_one_image_from_the_repository_root(compose_config: dict[str, Any]) -> None:
    built = {n: s["build"] for n, s in compose_config["services"].items() if "build" in s}
    assert list(built) == ["namenode"]
    assert Path(built["namenode"]["context"]) == REPO
    assert built["namenode"]["dockerfile"] == "hadoop/docker/Dockerfile"
    images = {s["image"] for s in compose_config["services"].values()}
    assert len(images) == 1
    hadoop_version = _pom_property("hadoop.version")
    assert images == {f"ccslam/hadoop-python:{hadoop_version}"}
    for name, spec in compose_config["services"].items():
        command = spec["command"]
        expected = ["ccslam-hadoop-start", name] if name in HADOOP_SERVICES else None
        assert command == expected or (
            name == "client" and "ccslam-hadoop-start config" in command[-1]
        )
    ignored = (REPO / ".dockerignore").read_text().split()
    assert {".git", ".venv", ".hadoop"} <= set(ignored)


def _pom_property(name: str) -> str:
    ns = {"m": "http://maven.apache.org/POM/4.0.0"}
    value = ET.parse(POM).getroot().findtext(f"m:properties/m:{name}", namespaces=ns)
    assert value, f"{POM}: no <{name}>"
    return value


def _dockerfile_packages() -> list[str]:
    """Every package of the Dockerfile's ``apt-get install`` commands."""
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    packages = []
    for words in re.findall(r"apt-get install ([^&\n]+)", text):
        packages += [w for w in words.split() if not w.startswith("-")]
    return packages


def test_dockerfile_takes_the_jars_of_the_pom_by_hadoop_cluster() -> None:
    text = DOCKERFILE.read_text()
    assert "/opt/ccslam/hadoop/cluster assemble" in text
    jar = f"hadoop-streaming-{_pom_property('streaming.version')}.jar"
    assert f"CCSLAM_HADOOP_STREAMING_JAR=/opt/hadoop/share/hadoop/tools/lib/{jar}" in text
    assert "FROM apache/" not in text


def test_dockerfile_packages_are_in_debians_lists() -> None:
    """Python 3.11 and OpenJDK 17 from the Debian release the Dockerfile names."""
    suite = re.search(r"^ARG DEBIAN=(\w+)", DOCKERFILE.read_text(), re.MULTILINE)
    assert suite, "Dockerfile: no ARG DEBIAN=<suite>"
    packages = _dockerfile_packages()
    assert {"openjdk-17-jre-headless", "python3", "python3-venv", "maven"} <= set(packages)
    apt_cache = shutil.which("apt-cache")
    os_release = Path("/etc/os-release")
    codename = re.search(
        r"^VERSION_CODENAME=(\w+)",
        os_release.read_text() if os_release.exists() else "",
        re.MULTILINE,
    )
    if apt_cache is None or codename is None or codename[1] != suite[1].split("-")[0]:
        pytest.skip(f"no apt-cache with Debian {suite[1]}'s lists on this machine")
    probe = [apt_cache, "show", "--no-all-versions", "base-files"]  # in every Debian
    if subprocess.run(probe, capture_output=True, check=False, timeout=60).returncode != 0:
        pytest.skip("apt-cache has no package lists (apt-get update)")
    for package in packages:
        show = subprocess.run(
            [apt_cache, "show", "--no-all-versions", package],
            capture_output=True,
            text=True,
            check=False,
            timeout=60,
        )
        assert show.returncode == 0, f"apt-cache show {package}: {show.stderr}"
        assert f"Package: {package}" in show.stdout
        if package == "python3":
            version = re.search(r"^Version: (\d+)\.(\d+)", show.stdout, re.MULTILINE)
            assert version is not None
            assert (3, 11) <= (int(version[1]), int(version[2])) < (3, 13), version[0]


# --- the running single-node cluster ----------------------------------------------------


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
