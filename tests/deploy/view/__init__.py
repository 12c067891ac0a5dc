"""Tests of deploy/view/."""
