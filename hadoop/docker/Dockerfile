# One image for every service of docker-compose.hadoop.yml. Build context: the repository root
# (docker-compose.hadoop.yml says so; .dockerignore keeps .venv, .hadoop, .git out).
#
# Built from parts the project already uses: Debian 12 (bookworm), whose python3 is 3.11 and
# which packages OpenJDK 17 (Debian 13's python3 is 3.13, above requires-python, and it has no
# openjdk-17), and the Hadoop jars hadoop/cluster assembles from Maven Central over
# hadoop/pom.xml (Hadoop 3.5.0, the streaming jar 3.4.2), assembled by the same code
# ('hadoop/cluster assemble'), so the compose cluster and the single node run one Hadoop.
# Every service runs hadoop/docker/start (on PATH as ccslam-hadoop-start).
ARG DEBIAN=bookworm-slim

# --- the jars: hadoop/cluster assemble into /opt/hadoop -------------------------------------
FROM debian:${DEBIAN} AS jars
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      maven openjdk-17-jre-headless \
 && rm -rf /var/lib/apt/lists/* \
 && ln -s "java-17-openjdk-$(dpkg --print-architecture)" /usr/lib/jvm/java-17
COPY hadoop/ /opt/ccslam/hadoop/
RUN CCSLAM_HADOOP_HOME=/opt/hadoop CCSLAM_HADOOP_JAVA_HOME=/usr/lib/jvm/java-17 CCSLAM_M2=/tmp/m2 \
      /opt/ccslam/hadoop/cluster assemble \
 && rm -rf /tmp/m2

# --- the image: Java 17, Python 3.11 with ccslam's dependencies, the jars, the start script --
FROM debian:${DEBIAN}
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      openjdk-17-jre-headless python3 python3-venv \
 && rm -rf /var/lib/apt/lists/* \
 && ln -s "java-17-openjdk-$(dpkg --print-architecture)" /usr/lib/jvm/java-17 \
 && useradd --create-home --shell /bin/bash hadoop
COPY --from=jars /opt/hadoop /opt/hadoop
COPY hadoop/ /opt/ccslam/hadoop/
# ccslam and its dependencies (numpy, scipy, mrjob 0.7.4) in one venv: the NodeManagers' tasks
# run its python (ccslam run: python_bin is the client's interpreter, the same path here).
COPY pyproject.toml README.md /tmp/ccslam-src/
COPY ccslam/ /tmp/ccslam-src/ccslam/
COPY jobs/ /tmp/ccslam-src/jobs/
RUN python3 -m venv /opt/ccslam-venv \
 && /opt/ccslam-venv/bin/pip install --no-cache-dir /tmp/ccslam-src \
 && /opt/ccslam-venv/bin/python -c "import numpy, scipy, mrjob, ccslam.jobs" \
 && rm -rf /tmp/ccslam-src \
 && mkdir -p /opt/hadoop/etc/hadoop /var/lib/ccslam-hadoop \
 && chown -R hadoop /opt/ccslam-venv /opt/hadoop/etc /opt/hadoop/logs /var/lib/ccslam-hadoop \
 && ln -s /opt/ccslam/hadoop/docker/start /usr/local/bin/ccslam-hadoop-start
ENV HADOOP_HOME=/opt/hadoop \
    HADOOP_CONF_DIR=/opt/hadoop/etc/hadoop \
    CCSLAM_HADOOP_DATA=/var/lib/ccslam-hadoop \
    CCSLAM_HADOOP_JAVA_HOME=/usr/lib/jvm/java-17 \
    JAVA_HOME=/usr/lib/jvm/java-17 \
    CCSLAM_HADOOP_BIN=/opt/hadoop/bin/hadoop \
    CCSLAM_HADOOP_STREAMING_JAR=/opt/hadoop/share/hadoop/tools/lib/hadoop-streaming-3.4.2.jar \
    PATH=/opt/ccslam-venv/bin:/opt/hadoop/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
USER hadoop
WORKDIR /home/hadoop
