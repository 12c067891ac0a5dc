"""Undirected interaction graphs: edge sets from a spec (complete, ring, knn, explicit), neighbour lists, incidence matrices."""

from __future__ import annotations

import numpy as np

Edge = tuple[int, int]


def edges_from_spec(spec: str | list, desired_positions_m: np.ndarray) -> list[Edge]:
    """(spec, R^{N x 3}) -> E: sorted undirected edges (i < j), no duplicates.

    spec is 'complete', 'ring', 'knn:K' (each agent joined to its K nearest agents in the desired
    formation, ties broken by lower index; the union is taken so the graph is symmetric) or an
    explicit list [[i, j], ...]. Raises ValueError on a bad spec, out-of-range index or self loop.
    """
    positions_m = np.asarray(desired_positions_m, dtype=float)
    if positions_m.ndim != 2 or positions_m.shape[0] < 1:
        raise ValueError(f"desired_positions_m must be (N, d) with N >= 1: got shape {positions_m.shape}")
    count = positions_m.shape[0]
    if isinstance(spec, str):
        name = spec.strip().lower()
        if name == "complete":
            return [(i, j) for i in range(count) for j in range(i + 1, count)]
        if name == "ring":
            if count < 2:
                return []
            return _canonical([(i, (i + 1) % count) for i in range(count)], count)
        if name.startswith("knn:"):
            return _knn_edges(name[4:], positions_m)
        raise ValueError(f"graph spec must be 'complete', 'ring', 'knn:K' or a list of [i, j] pairs: got {spec!r}")
    if isinstance(spec, (list, tuple, np.ndarray)):
        pairs = []
        for item in spec:
            if len(item) != 2:
                raise ValueError(f"each edge must be a pair [i, j]: got {list(item)!r}")
            i, j = item
            if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (i, j)):
                raise ValueError(f"edge indices must be integers: got {list(item)!r}")
            pairs.append((int(i), int(j)))
        return _canonical(pairs, count)
    raise ValueError(f"graph spec must be a string or a list of [i, j] pairs: got {type(spec).__name__}")


def _knn_edges(k_text: str, positions_m: np.ndarray) -> list[Edge]:
    try:
        k = int(k_text)
    except ValueError:
        raise ValueError(f"knn:K needs an integer K: got {k_text!r}") from None
    count = positions_m.shape[0]
    if k < 1 or k > count - 1:
        raise ValueError(f"knn:K needs 1 <= K <= N-1 = {count - 1}: got K = {k}")
    gap_m = np.linalg.norm(positions_m[:, None, :] - positions_m[None, :, :], axis=-1)
    # Round so that equal distances of a symmetric shape tie exactly and break by index.
    rounded = np.round(gap_m / max(np.max(gap_m), 1e-300), 9)
    pairs = []
    for i in range(count):
        others = np.array([j for j in range(count) if j != i])
        order = np.lexsort((others, rounded[i, others]))
        pairs.extend((i, int(j)) for j in others[order[:k]])
    return _canonical(pairs, count)


def _canonical(pairs: list[Edge], count: int) -> list[Edge]:
    edges = set()
    for i, j in pairs:
        if not (0 <= i < count and 0 <= j < count):
            raise ValueError(f"edge ({i}, {j}) has an index outside 0..{count - 1}")
        if i == j:
            raise ValueError(f"edge ({i}, {j}) is a self loop")
        edges.add((min(i, j), max(i, j)))
    return sorted(edges)


def neighbour_lists(edges: list[Edge], count: int) -> list[list[int]]:
    """(E, N) -> list of N sorted neighbour-id lists of the undirected graph."""
    neighbours: list[set[int]] = [set() for _ in range(count)]
    for i, j in _canonical(list(edges), count):
        neighbours[i].add(j)
        neighbours[j].add(i)
    return [sorted(ids) for ids in neighbours]


def incidence_matrix(edges: list[Edge], count: int) -> np.ndarray:
    """(E, N) -> H in R^{|E| x N}: row k of edge (i, j) has -1 at i and +1 at j, so H p stacks p_j - p_i."""
    edges = [(int(i), int(j)) for i, j in edges]
    for i, j in edges:
        if not (0 <= i < count and 0 <= j < count) or i == j:
            raise ValueError(f"edge ({i}, {j}) is not a valid edge between distinct agents 0..{count - 1}")
    incidence = np.zeros((len(edges), count))
    for row, (i, j) in enumerate(edges):
        incidence[row, i] = -1.0
        incidence[row, j] = 1.0
    return incidence


def connected_components(edges: list[Edge], count: int) -> list[list[int]]:
    """(E, N) -> the connected components of the undirected graph, each a sorted id list."""
    neighbours = neighbour_lists(edges, count)
    seen = [False] * count
    components = []
    for start in range(count):
        if seen[start]:
            continue
        stack, component = [start], []
        seen[start] = True
        while stack:
            node = stack.pop()
            component.append(node)
            for other in neighbours[node]:
                if not seen[other]:
                    seen[other] = True
                    stack.append(other)
        components.append(sorted(component))
    return components
