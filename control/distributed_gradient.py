"""Tron's distributed gradient framework: global cost (eq. 5), node and edge updates (eq. 7-8), projection (eq. 17)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from control.pairwise_costs import PairwiseTerms
from control.so3 import exp_so3


class PairwiseCost(Protocol):
    """A pairwise cost over directed edges: terms(x_i, x_j, y_ij) -> PairwiseTerms; manifold 'euclidean' or 'so3'."""

    manifold: str

    def terms(self, x_i: np.ndarray, x_j: np.ndarray, y_ij: np.ndarray | None) -> PairwiseTerms:
        """(x_i, x_j, y_ij) per directed edge -> PairwiseTerms (phi_ij and its gradients)."""
        ...


def directed_edges(edges: list[tuple[int, int]]) -> np.ndarray:
    """E -> R^{2|E| x 2}: both directions of each undirected edge, (i, j) rows first then (j, i) (symmetric graph of Tron)."""
    index = np.asarray(edges, dtype=int).reshape(-1, 2)
    return np.concatenate([index, index[:, ::-1]], axis=0)


def global_cost(cost: PairwiseCost, x: np.ndarray, y: np.ndarray | None, directed: np.ndarray) -> float:
    """(phi_ij, x, y) -> R: phi(x, y) = sum_{(i,j) in E} phi_ij(x_i, x_j, y_ij), Tron eq. 5."""
    return float(np.sum(cost.terms(x[directed[:, 0]], x[directed[:, 1]], y).value))


def network_gradient(
    cost: PairwiseCost, x: np.ndarray, y: np.ndarray | None, directed: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """(phi_ij, x, y) -> (grad_x phi, grad_y phi): node i sums grad_{x_i} phi_ij + grad_{x_i} phi_ji over its edges (eq. 7-8).

    Each node's entry uses only its own edges' terms, so a node computes it from neighbour data alone.
    """
    terms = cost.terms(x[directed[:, 0]], x[directed[:, 1]], y)
    count = x.shape[0]
    width = terms.grad_i.shape[1]
    gradient = np.zeros((count, width))
    for axis in range(width):
        gradient[:, axis] = np.bincount(directed[:, 0], weights=terms.grad_i[:, axis], minlength=count)
        gradient[:, axis] += np.bincount(directed[:, 1], weights=terms.grad_j[:, axis], minlength=count)
    return gradient, terms.grad_y


def project_distances(y: np.ndarray, constrained: np.ndarray, minimum: float = 1.0) -> np.ndarray:
    """R^E -> R^E: projection onto lambda_ij >= minimum on the constrained edges, Tron eq. 17 (scale gauge)."""
    return np.where(constrained, np.maximum(y, minimum), y)


def gradient_step(
    cost: PairwiseCost,
    x: np.ndarray,
    y: np.ndarray | None,
    directed: np.ndarray,
    gain: float,
    dt: float,
    y_constrained: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(x, y) -> (x+, y+): one Euler step of eq. 7-8 with gain k; rotations retract with R exp(-dt k hat(grad)) (eq. 29).

    y_constrained marks the edges whose y is projected onto y >= 1 after the step (eq. 17).
    """
    if not np.isfinite(gain) or gain <= 0.0:
        raise ValueError(f"gain must be > 0: got {gain!r}")
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be > 0: got {dt!r}")
    grad_x, grad_y = network_gradient(cost, x, y, directed)
    if cost.manifold == "so3":
        x_next = x @ exp_so3(-dt * gain * grad_x)
    else:
        x_next = x - dt * gain * grad_x
    y_next = None
    if y is not None and grad_y is not None:
        y_next = y - dt * gain * grad_y
        if y_constrained is not None:
            y_next = project_distances(y_next, y_constrained)
    return x_next, y_next


def minimise(
    cost: PairwiseCost,
    x0: np.ndarray,
    y0: np.ndarray | None,
    directed: np.ndarray,
    *,
    gain: float,
    dt: float,
    iterations: int,
    y_constrained: np.ndarray | None = None,
    record_every: int = 1,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(x0, y0) -> (x, y, phi history): iterate gradient_step; the history holds phi (eq. 5) every record_every steps."""
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0: got {iterations}")
    x = np.array(x0, dtype=float, copy=True)
    y = None if y0 is None else np.array(y0, dtype=float, copy=True)
    if y is not None and y_constrained is not None:
        y = project_distances(y, y_constrained)
    history = [global_cost(cost, x, y, directed)]
    for step in range(iterations):
        x, y = gradient_step(cost, x, y, directed, gain, dt, y_constrained)
        if (step + 1) % record_every == 0:
            history.append(global_cost(cost, x, y, directed))
    return x, y, np.asarray(history)
