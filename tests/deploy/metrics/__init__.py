"""Tests of deploy/metrics/."""
