"""Tests of deploy/nodes/."""
