"""Tests of deploy/carry/."""
