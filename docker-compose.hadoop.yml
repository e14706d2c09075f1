# A multi-node Hadoop for ccslam, from the official apache/hadoop image (+ hadoop/docker/Dockerfile:
# Python 3, numpy, scipy, mrjob). Hadoop settings: hadoop/config.env (shared with the single-node
# hadoop/cluster) then hadoop/docker/compose.env (Docker-only). See docs/hadoop.md.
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
      context: hadoop/docker
      args:
        HADOOP_VERSION: "3.5.0"
    hostname: namenode
    command: ["hdfs", "namenode"]
    ports:
      - "127.0.0.1:9870:9870"

  datanode:
    <<: *hadoop
    command: ["hdfs", "datanode"]
    depends_on: [namenode]

  resourcemanager:
    <<: *hadoop
    hostname: resourcemanager
    command: ["yarn", "resourcemanager"]
    depends_on: [namenode]
    ports:
      - "127.0.0.1:8088:8088"

  nodemanager:
    <<: *hadoop
    command: ["yarn", "nodemanager"]
    depends_on: [resourcemanager]

  historyserver:
    <<: *hadoop
    hostname: historyserver
    command: ["mapred", "historyserver"]
    depends_on: [namenode]
    ports:
      - "127.0.0.1:19888:19888"

  # Runs mrjob / ccslam against the cluster. The project is mounted read-only and installed
  # from a copy (no build files written into the checkout).
  client:
    <<: *hadoop
    hostname: client
    depends_on: [namenode, resourcemanager, historyserver]
    volumes:
      - .:/work/ccslam:ro
    working_dir: /home/hadoop
    environment:
      MRJOB_CONF: /home/hadoop/mrjob.conf
    command:
      - bash
      - -c
      - |
        set -e
        mkdir -p /tmp/ccslam-src
        tar -C /work/ccslam --exclude=./.venv --exclude=./.hadoop --exclude=./.git -cf - . \
          | tar -C /tmp/ccslam-src -xf -
        pip install --no-cache-dir --no-deps /tmp/ccslam-src
        printf 'runners:\n  hadoop:\n    python_bin: /opt/ccslam-venv/bin/python\n    hadoop_tmp_dir: hdfs:///tmp/mrjob\n' > /home/hadoop/mrjob.conf
        exec sleep infinity
