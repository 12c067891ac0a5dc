"""Bearing and distance rigidity: rigidity matrices, infinitesimal and generic rigidity tests, human-readable reasons."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.graphs import Edge, connected_components

RANK_TOLERANCE = 1e-9
FLEX_AGENT_FRACTION = 0.1
MAX_CLUSTER_SEARCH_AGENTS = 16


@dataclass(frozen=True)
class RigidityReport:
    """Result of a rigidity test; reason is '' when rigid, else a sentence naming the flexing agents."""

    rigid: bool
    rank: int
    expected_rank: int
    reason: str


def _positions_in_dimension(positions_m: np.ndarray, dimension: int) -> np.ndarray:
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3: got {dimension!r}")
    positions = np.asarray(positions_m, dtype=float)
    if positions.ndim != 2 or positions.shape[1] < dimension:
        raise ValueError(f"positions_m must be (N, {dimension}) or (N, 3): got shape {positions.shape}")
    return positions[:, :dimension]


def _edge_vectors(positions: np.ndarray, edges: list[Edge]) -> np.ndarray:
    count = positions.shape[0]
    for i, j in edges:
        if not (0 <= i < count and 0 <= j < count) or i == j:
            raise ValueError(f"edge ({i}, {j}) is not a valid edge between distinct agents 0..{count - 1}")
    if not edges:
        return np.zeros((0, positions.shape[1]))
    index = np.asarray(edges, dtype=int)
    vectors = positions[index[:, 1]] - positions[index[:, 0]]
    lengths = np.linalg.norm(vectors, axis=1)
    if np.any(lengths < 1e-12):
        k = int(np.argmin(lengths))
        raise ValueError(f"agents {edges[k][0]} and {edges[k][1]} of edge {edges[k]} coincide")
    return vectors


def bearing_rigidity_matrix(positions_m: np.ndarray, edges: list[Edge], dimension: int) -> np.ndarray:
    """R^{N x d} x E -> R^{d|E| x dN}: Zhao-Zelazo bearing rigidity matrix diag(P_{g_k}/||e_k||)(H kron I_d)."""
    positions = _positions_in_dimension(positions_m, dimension)
    vectors = _edge_vectors(positions, list(edges))
    count, d = positions.shape
    matrix = np.zeros((d * len(edges), d * count))
    for k, (i, j) in enumerate(edges):
        length = np.linalg.norm(vectors[k])
        g = vectors[k] / length
        block = (np.eye(d) - np.outer(g, g)) / length
        matrix[d * k : d * k + d, d * j : d * j + d] = block
        matrix[d * k : d * k + d, d * i : d * i + d] = -block
    return matrix


def distance_rigidity_matrix(positions_m: np.ndarray, edges: list[Edge], dimension: int) -> np.ndarray:
    """R^{N x d} x E -> R^{|E| x dN}: rigidity matrix, row k = d(||p_j - p_i||^2 / 2)/dp, (p_j - p_i)^T at j, -(.)^T at i."""
    positions = _positions_in_dimension(positions_m, dimension)
    vectors = _edge_vectors(positions, list(edges))
    count, d = positions.shape
    matrix = np.zeros((len(edges), d * count))
    for k, (i, j) in enumerate(edges):
        matrix[k, d * j : d * j + d] = vectors[k]
        matrix[k, d * i : d * i + d] = -vectors[k]
    return matrix


def _trivial_motions(positions: np.ndarray, kind: str) -> np.ndarray:
    count, d = positions.shape
    motions = [np.tile(np.eye(d)[axis], count) for axis in range(d)]
    centred = positions - positions.mean(axis=0)
    if kind == "bearing":
        motions.append(centred.reshape(-1))
    else:
        for a in range(d):
            for b in range(a + 1, d):
                generator = np.zeros((d, d))
                generator[a, b], generator[b, a] = -1.0, 1.0
                motions.append((centred @ generator.T).reshape(-1))
    return np.array(motions).T


def _report(matrix: np.ndarray, positions: np.ndarray, edges: list[Edge], kind: str) -> RigidityReport:
    count, d = positions.shape
    if kind == "bearing":
        expected = 0 if count < 2 else d * count - d - 1
        formula = "dn-d-1"
        invariant = "any measured bearing"
    else:
        expected = count * (count - 1) // 2 if count <= d else d * count - d * (d + 1) // 2
        formula = "dn-d(d+1)/2" if count > d else "n(n-1)/2"
        invariant = "any edge length"
    if matrix.size == 0:
        singular = np.zeros(0)
        vh = np.eye(d * count)
    else:
        _, singular, vh = np.linalg.svd(matrix)
    scale = max(float(singular[0]) if singular.size else 0.0, 1.0)
    rank = int(np.sum(singular > RANK_TOLERANCE * scale))
    if rank >= expected:
        return RigidityReport(True, rank, expected, "")
    head = f"{kind} rigidity matrix has rank {rank}, needs {expected} = {formula} (n={count}, d={d})"
    components = connected_components(edges, count)
    if len(components) > 1:
        groups = ", ".join("{" + ", ".join(map(str, c)) + "}" for c in components)
        return RigidityReport(False, rank, expected, f"{head}: the graph is disconnected into {groups}")
    rigid_cluster = _largest_rigid_cluster(positions, edges, kind)
    if rigid_cluster is None:
        null_space = vh[rank:].T
        trivial, _ = np.linalg.qr(_trivial_motions(positions, kind))
        flexes = null_space - trivial @ (trivial.T @ null_space)
        u, s, _ = np.linalg.svd(flexes, full_matrices=False)
        motion = np.linalg.norm(u[:, 0].reshape(count, d), axis=1) if s.size else np.zeros(count)
        moving = [int(a) for a in np.flatnonzero(motion > FLEX_AGENT_FRACTION * np.max(motion, initial=0.0))]
        tail = f"agents {_set_text(moving)} can move relative to the rest"
    else:
        moving = [a for a in range(count) if a not in rigid_cluster]
        tail = f"agents {_set_text(moving)} can move relative to agents {_set_text(sorted(rigid_cluster))}"
    return RigidityReport(False, rank, expected, f"{head}: {tail} without changing {invariant}")


def _set_text(agents: list[int]) -> str:
    return "{" + ", ".join(map(str, agents)) + "}"


def _is_rigid_subset(positions: np.ndarray, edges: list[Edge], subset: set[int], kind: str) -> bool:
    order = sorted(subset)
    local = {agent: k for k, agent in enumerate(order)}
    sub_edges = [(local[i], local[j]) for i, j in edges if i in subset and j in subset]
    sub_positions = positions[order]
    d = positions.shape[1]
    build = bearing_rigidity_matrix if kind == "bearing" else distance_rigidity_matrix
    matrix = build(sub_positions, sub_edges, d)
    n = len(order)
    if kind == "bearing":
        expected = d * n - d - 1
    else:
        expected = n * (n - 1) // 2 if n <= d else d * n - d * (d + 1) // 2
    if matrix.size == 0:
        return expected <= 0
    singular = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(singular > RANK_TOLERANCE * max(singular[0], 1.0))) >= expected


def _largest_rigid_cluster(positions: np.ndarray, edges: list[Edge], kind: str) -> set[int] | None:
    """Largest rigid sub-framework grown greedily (one agent, then two at a time) from each edge; None if too big."""
    count = positions.shape[0]
    if count > MAX_CLUSTER_SEARCH_AGENTS or not edges:
        return None
    best: set[int] = set()
    for i, j in edges:
        if i in best and j in best:
            continue
        cluster = {i, j}
        grown = True
        while grown:
            grown = False
            outside = [a for a in range(count) if a not in cluster]
            candidates = [(a,) for a in outside] + [(a, b) for k, a in enumerate(outside) for b in outside[k + 1 :]]
            for extra in candidates:
                if _is_rigid_subset(positions, edges, cluster | set(extra), kind):
                    cluster |= set(extra)
                    grown = True
                    break
        if len(cluster) > len(best):
            best = cluster
    return best


def bearing_rigidity(positions_m: np.ndarray, edges: list[Edge], dimension: int) -> RigidityReport:
    """(R^{N x d}, E, d) -> RigidityReport: infinitesimal bearing rigidity, rank R_B = dn - d - 1 (Zhao-Zelazo)."""
    positions = _positions_in_dimension(positions_m, dimension)
    edges = [(int(i), int(j)) for i, j in edges]
    return _report(bearing_rigidity_matrix(positions, edges, dimension), positions, edges, "bearing")


def distance_rigidity(positions_m: np.ndarray, edges: list[Edge], dimension: int) -> RigidityReport:
    """(R^{N x d}, E, d) -> RigidityReport: infinitesimal distance rigidity, rank R = dn - d(d+1)/2 (Asimow-Roth)."""
    positions = _positions_in_dimension(positions_m, dimension)
    edges = [(int(i), int(j)) for i, j in edges]
    return _report(distance_rigidity_matrix(positions, edges, dimension), positions, edges, "distance")


def generic_rigidity(
    edges: list[Edge], count: int, dimension: int, kind: str, rng: np.random.Generator, trials: int = 3
) -> RigidityReport:
    """(E, N, d, kind) -> RigidityReport: generic rigidity of the graph, tested on random realisations.

    A graph is generically rigid iff one generic realisation is infinitesimally rigid, so the best of
    `trials` Gaussian realisations is reported.
    """
    if kind not in ("bearing", "distance"):
        raise ValueError(f"kind must be 'bearing' or 'distance': got {kind!r}")
    if trials < 1:
        raise ValueError(f"trials must be >= 1: got {trials}")
    test = bearing_rigidity if kind == "bearing" else distance_rigidity
    best = None
    for _ in range(trials):
        report = test(rng.standard_normal((count, dimension)), edges, dimension)
        if best is None or report.rank > best.rank:
            best = report
        if report.rigid:
            break
    return best
