# A multi-node Hadoop for ccslam: one image (hadoop/docker/Dockerfile: Debian 12, OpenJDK 17,
# Python 3.11 with ccslam, the Hadoop 3.5.0 jars hadoop/cluster assembles from hadoop/pom.xml).
# Every service runs hadoop/docker/start, which writes the *-site.xml with the same code as the
# single-node hadoop/cluster (hadoop/lib.sh) from hadoop/config.env (shared with it), then
# hadoop/docker/compose.env (Docker-only), then the service's environment:. See docs/hadoop.md.
#
#   docker-compose -f docker-compose.hadoop.yml up -d --build --scale datanode=3 --scale nodemanager=8
#   docker-compose -f docker-compose.hadoop.yml exec client ccslam run --runner hadoop ...
#   docker-compose -f docker-compose.hadoop.yml down
#
# datanode and nodemanager have no container_name, hostname or host port, so --scale works.
# Web UIs are published on 127.0.0.1 only: NameNode :9870, ResourceManager :8088, history :19888.

x-hadoop: &hadoop
  image: ccslam/hadoop-python:3.5.0
  env_file:
    - hadoop/config.env
    - hadoop/docker/compose.env

services:
  namenode:
    <<: *hadoop
    build:
      context: .
      dockerfile: hadoop/docker/Dockerfile
    hostname: namenode
    command: ["ccslam-hadoop-start", "namenode"]
    ports:
      - "127.0.0.1:9870:9870"

  datanode:
    <<: *hadoop
    command: ["ccslam-hadoop-start", "datanode"]
    depends_on: [namenode]

  resourcemanager:
    <<: *hadoop
    hostname: resourcemanager
    command: ["ccslam-hadoop-start", "resourcemanager"]
    depends_on: [namenode]
    ports:
      - "127.0.0.1:8088:8088"

  nodemanager:
    <<: *hadoop
    command: ["ccslam-hadoop-start", "nodemanager"]
    depends_on: [resourcemanager]

  historyserver:
    <<: *hadoop
    hostname: historyserver
    command: ["ccslam-hadoop-start", "historyserver"]
    depends_on: [namenode]
    ports:
      - "127.0.0.1:19888:19888"

  # Runs ccslam against the cluster (the image's ccslam; CCSLAM_HADOOP_BIN and
  # CCSLAM_HADOOP_STREAMING_JAR are set in the image). The checkout is mounted read-only and a
  # copy of it is installed over the image's ccslam at start, so edits need no rebuild.
  client:
    <<: *hadoop
    hostname: client
    depends_on: [namenode, resourcemanager, historyserver]
    volumes:
      - .:/work/ccslam:ro
    command:
      - bash
      - -c
      - |
        set -e
        ccslam-hadoop-start config
        mkdir -p /tmp/ccslam-src
        tar -C /work/ccslam --exclude=./.venv --exclude=./.hadoop --exclude=./.git -cf - . \
          | tar -C /tmp/ccslam-src -xf -
        pip install --no-cache-dir --no-deps /tmp/ccslam-src
        exec sleep infinity
