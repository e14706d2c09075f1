# One image for every service of docker-compose.hadoop.yml: the official Hadoop image plus a
# Python venv with numpy, scipy and mrjob. The NodeManagers run the Python mappers and reducers
# (mrjob's python_bin: /opt/ccslam-venv/bin/python); the client service adds ccslam at start.
#
# apache/hadoop:3.5.0 is the image of Apache's docker-hadoop-3.5.0 branch (HADOOP-19814: JDK 17
# on Ubuntu 24.04), the same Hadoop as hadoop/cluster. Not pulled here (no Docker engine on the
# machine this was written on). If the tag is missing, build with --build-arg HADOOP_VERSION=3.4.3
# (Ubuntu 22.04 base, apt-get works the same).
ARG HADOOP_VERSION=3.5.0
FROM apache/hadoop:${HADOOP_VERSION}

USER root
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3 python3-venv \
 && rm -rf /var/lib/apt/lists/*
# mrjob 0.7.4 on Python 3.12 (Ubuntu 24.04) needs setuptools (pkg_resources). The venv belongs to
# user hadoop so that the client service can pip-install ccslam into it.
RUN python3 -m venv /opt/ccslam-venv \
 && /opt/ccslam-venv/bin/pip install --no-cache-dir numpy scipy mrjob==0.7.4 PyYAML setuptools \
 && /opt/ccslam-venv/bin/python -c "import numpy, scipy, mrjob" \
 && chown -R hadoop /opt/ccslam-venv
ENV PATH=/opt/ccslam-venv/bin:$PATH
USER hadoop
