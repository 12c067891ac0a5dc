"""Tests of deploy/run/."""
