"""One KCF node over a window (control.kcf_delayed): late information fused into its iteration and re-run is the
filter that had it on time; an iteration the node never measured enters with its neighbours' information; rows
older than the window are dropped and counted once."""

import numpy as np
import pytest

from control.kalman_consensus import kcf_node_step
from control.kcf_delayed import DUPLICATE, EARLY, LATE, ON_TIME, TOO_OLD, DelayedKcfNode

A, Q, P0 = np.eye(2), 0.5 * np.eye(2), 10.0 * np.eye(2)
U = 0.1 * np.eye(2)


def _info(rng, n):
    return [(rng.normal(0, 1, 2), U.copy()) for _ in range(n)]


def _reference(own, theirs, skipped=()):
    """Each iteration's x_hat of the plain node step, eps = 0, every neighbour's information on time; an iteration
    in `skipped` without the node's own measurement."""
    mean, cov, out = np.zeros(2), P0.copy(), []
    for k, ((u, big_u), rows) in enumerate(zip(own, theirs)):
        if k in skipped:
            u, big_u = np.zeros(2), np.zeros((2, 2))
        y = u + sum(r[0] for r in rows)
        s = big_u + sum(r[1] for r in rows)
        x_hat, mean, cov = kcf_node_step(mean, cov, y, s, np.zeros((0, 2)), A, Q, 0.0)
        out.append(x_hat)
    return out


def test_information_three_iterations_late_and_a_skipped_iteration_give_the_on_time_filter():
    rng = np.random.default_rng(3)
    n, delay, skip = 30, 3, 12
    own = _info(rng, n)
    theirs = [_info(rng, 2) for _ in range(n)]
    node = DelayedKcfNode(np.zeros(2), P0, A, Q, 0.0, window=10)
    outcomes, closed = [], {}
    for t in range(n + delay + 1):
        for j in (0, 1):  # the rows of iteration t - delay arrive now
            k = t - delay
            if 0 <= k < n:
                outcomes.append(node.offer(j, k, *theirs[k][j], np.zeros(2)))
        node.repropagate()
        node.fuse()
        if t < n and t != skip:  # the tick of iteration `skip` was missed: its measurement never taken
            node.open(t, *own[t])
        closed.update(node.closed)
        node.closed = []
    node.repropagate()
    node.fuse()
    reference = _reference(own, theirs, skipped=(skip,))
    np.testing.assert_allclose(node.newest_estimate, reference[-1], atol=1e-9)
    assert sorted(closed) == list(range(n - 10))  # each iteration's final estimate once it left the window ...
    for k, x_hat in closed.items():
        np.testing.assert_allclose(x_hat, reference[k], atol=1e-9)  # ... the on-time filter's, skipped one too
    assert outcomes.count(LATE) == 2 * n and ON_TIME not in outcomes


def test_rows_older_than_the_window_are_too_old_once_and_a_row_ahead_waits():
    node = DelayedKcfNode(np.zeros(2), P0, A, Q, 0.3, window=2)
    for k in range(6):
        node.open(k, np.zeros(2), U)
        node.fuse()
    assert node.offer(0, 1, np.zeros(2), U, np.zeros(2)) == TOO_OLD
    assert node.offer(0, 1, np.zeros(2), U, np.zeros(2)) == DUPLICATE  # a later share's copy: counted once
    assert node.offer(0, 4, np.ones(2), U, np.zeros(2)) == LATE
    assert node.offer(0, 4, np.ones(2), U, np.zeros(2)) == DUPLICATE
    assert node.offer(1, 7, np.ones(2), U, np.zeros(2)) == EARLY  # a neighbour ahead: kept for its iteration
    assert node.repropagate() == 2  # iterations 4 and 5 re-run
    node.open(6, np.zeros(2), U)
    node.fuse()
    node.open(7, np.zeros(2), U)
    assert node.offer(1, 7, np.ones(2), U, np.zeros(2)) == DUPLICATE  # it came in with the opening
    with pytest.raises(ValueError):
        node.open(8, np.zeros(2), U)  # 7 not fused yet
    with pytest.raises(ValueError):
        DelayedKcfNode(np.zeros(2), P0, A, Q, 0.3, window=-1)


def test_without_a_window_late_information_is_dropped():
    node = DelayedKcfNode(np.zeros(2), P0, A, Q, 0.3, window=0)
    node.open(0, np.zeros(2), U)
    assert node.offer(0, 0, np.ones(2), U, np.zeros(2)) == ON_TIME
    node.fuse()
    node.open(1, np.zeros(2), U)
    assert node.offer(1, 0, np.ones(2), U, np.zeros(2)) == TOO_OLD
    assert node.repropagate() == 0
