"""Tests of deploy/hosts/."""
