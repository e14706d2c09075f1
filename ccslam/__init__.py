"""ccslam: cooperative multi-robot FastSLAM 2.0 as a batch service on Hadoop."""

__version__ = "0.1.0"
