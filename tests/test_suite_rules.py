"""The suite's own rules hold: a test that overruns its timeout fails (pytest-timeout is loaded and active)."""

import pytest


def test_a_test_over_its_timeout_fails(pytester: pytest.Pytester):
    pytester.makepyfile(test_hangs="""
        import threading

        def test_hangs():
            threading.Event().wait(30)  # a hang: nothing will ever set it
    """)
    result = pytester.runpytest("--timeout=1", "-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*Timeout*"])


def test_pyproject_bounds_every_test(pytestconfig: pytest.Config):
    assert pytestconfig.pluginmanager.hasplugin("timeout")
    assert float(pytestconfig.getini("timeout")) > 0
