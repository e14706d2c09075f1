"""The mrjob jobs: thin classes over :mod:`ccslam.pipeline`."""
