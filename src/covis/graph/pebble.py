"""Combinatorial rigidity in the plane: the (2,3) pebble game (Jacobs & Hendrickson 1997).

Every node holds two pebbles; an edge is *independent* when four pebbles can be gathered
on its two ends, and is then covered by one of them (stored as a directed edge from the
covering node). A rejected edge closes a circuit of the rigidity matroid: the nodes
reachable from its ends form the smallest tight (rigid) set containing it, and every
independent edge inside that set lies on the circuit. That gives redundant rigidity
(no edge is a coloop) in the same pass. Rigid components are found afterwards by pinning
three pebbles on an edge and growing the set of nodes that cannot reach a free pebble.
Generic global rigidity in the plane is 3-connectivity plus redundant rigidity (Jackson &
Jordan 2005); graphs with N <= 3 are globally rigid iff complete.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from covis.graph._validate import check_edges
from covis.graph.triconnectivity import is_three_connected

__all__ = [
    "PebbleGameResult",
    "generically_rigid",
    "globally_rigid",
    "is_three_connected",
    "pebble_game",
    "redundantly_rigid",
    "rigid_components",
]


@dataclass(frozen=True, eq=False)
class PebbleGameResult:
    """Outcome of the (2,3) pebble game on a graph with ``n_nodes`` nodes.

    ``independent[k]``: edge k is in the pebble-game basis; ``rank`` = number of those
    (the generic rank of the rigidity matrix); ``in_circuit[k]``: edge k lies on a circuit
    (removing it keeps the rank); ``components``: rigid components as sorted node lists
    (isolated nodes are singletons), or None when not requested.
    """

    n_nodes: int
    independent: npt.NDArray[np.bool_]
    in_circuit: npt.NDArray[np.bool_]
    rank: int
    components: list[list[int]] | None

    @property
    def generically_rigid(self) -> bool:
        return self.n_nodes <= 1 or self.rank == 2 * self.n_nodes - 3

    @property
    def redundantly_rigid(self) -> bool:
        return self.generically_rigid and bool(self.in_circuit.all())


class _Game:
    """Mutable pebble-game state (internal; every call builds its own)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.pebbles = [2] * n
        self.out: list[list[int]] = [[] for _ in range(n)]
        self.seen = [0] * n
        self.parent = [-1] * n
        self.stamp = 0

    def find_pebble(self, root: int, avoid: int) -> bool:
        """Bring one free pebble to ``root`` along a directed path, never taking ``avoid``'s."""
        self.stamp += 1
        stamp, seen, parent, out, pebbles = self.stamp, self.seen, self.parent, self.out, self.pebbles
        seen[root] = stamp
        stack = [root]
        while stack:
            x = stack.pop()
            for y in out[x]:
                if seen[y] == stamp:
                    continue
                seen[y] = stamp
                parent[y] = x
                if y != avoid and pebbles[y] > 0:
                    pebbles[y] -= 1
                    while y != root:  # reverse the path root -> ... -> y
                        px = parent[y]
                        out[px].remove(y)
                        out[y].append(px)
                        y = px
                    pebbles[root] += 1
                    return True
                stack.append(y)
        return False

    def gather(self, u: int, v: int, need_u: int, need_v: int) -> bool:
        while self.pebbles[u] < need_u:
            if not self.find_pebble(u, v):
                break
        while self.pebbles[v] < need_v:
            if not self.find_pebble(v, u):
                break
        return self.pebbles[u] >= need_u and self.pebbles[v] >= need_v

    def reach(self, roots: tuple[int, ...]) -> list[int]:
        """Nodes reachable from ``roots`` along covered (directed) edges, roots included."""
        self.stamp += 1
        stamp, seen, out = self.stamp, self.seen, self.out
        found = list(roots)
        for r in roots:
            seen[r] = stamp
        stack = list(roots)
        while stack:
            x = stack.pop()
            for y in out[x]:
                if seen[y] != stamp:
                    seen[y] = stamp
                    found.append(y)
                    stack.append(y)
        return found

    def can_free_pebble(self, w: int, u: int, v: int, floppy: list[bool],
                        rigid: list[bool]) -> bool:
        """Can a free pebble (not on pinned ``u``, ``v``) reach ``w``? Caches the answer."""
        if self.pebbles[w] > 0:
            floppy[w] = True
            return True
        self.stamp += 1
        stamp, seen, parent, out, pebbles = self.stamp, self.seen, self.parent, self.out, self.pebbles
        seen[w] = stamp
        parent[w] = -1
        visited = [w]
        stack = [w]
        while stack:
            x = stack.pop()
            for y in out[x]:
                if seen[y] == stamp or rigid[y]:
                    continue
                seen[y] = stamp
                parent[y] = x
                if floppy[y] or (y != u and y != v and pebbles[y] > 0):
                    z = y
                    while z != -1:  # everything on the path reaches the pebble
                        floppy[z] = True
                        z = parent[z]
                    return True
                visited.append(y)
                stack.append(y)
        for x in visited:
            rigid[x] = True
        return False


def _play(n: int, e: npt.NDArray[np.int64]) -> tuple[_Game, npt.NDArray[np.bool_],
                                                     npt.NDArray[np.bool_]]:
    game = _Game(n)
    n_e = e.shape[0]
    independent = np.zeros(n_e, dtype=np.bool_)
    in_circuit = np.zeros(n_e, dtype=np.bool_)
    edge_id: dict[tuple[int, int], int] = {}
    # label[x]: a tight set known to contain x (members[label] lists it). Two ends with the
    # same label lie in one tight set, so the edge is dependent and every independent edge
    # of that set is already marked as lying on a circuit. Tight sets sharing two nodes
    # are merged: their union is tight and has no independent edge outside the two.
    label = [-1] * n
    members: list[list[int]] = []
    for k in range(n_e):
        u, v = int(e[k, 0]), int(e[k, 1])
        edge_id[(min(u, v), max(u, v))] = k
        if label[u] != -1 and label[u] == label[v]:
            in_circuit[k] = True
            continue
        if game.gather(u, v, 2, 2):
            game.pebbles[u] -= 1
            game.out[u].append(v)
            independent[k] = True
            continue
        in_circuit[k] = True
        tight = game.reach((u, v))
        for x in tight:
            for y in game.out[x]:
                in_circuit[edge_id[(min(x, y), max(x, y))]] = True
        _merge_tight(tight, label, members)
    return game, independent, in_circuit


def _merge_tight(tight: list[int], label: list[int], members: list[list[int]]) -> None:
    """Record the tight set ``tight``, merged with known tight sets sharing >= 2 of its nodes."""
    count: dict[int, int] = {}
    for x in tight:
        if label[x] != -1:
            count[label[x]] = count.get(label[x], 0) + 1
    overlapping = [lab for lab, c in count.items() if c >= 2]
    if overlapping:
        target = max(overlapping, key=lambda lab: len(members[lab]))
    else:
        target = len(members)
        members.append([])
    group = members[target]
    for lab in overlapping:
        if lab != target:
            for x in members[lab]:
                if label[x] != target:
                    label[x] = target
                    group.append(x)
            members[lab] = []
    for x in tight:
        if label[x] != target:
            label[x] = target
            group.append(x)


def _components(game: _Game, n: int, e: npt.NDArray[np.int64],
                independent: npt.NDArray[np.bool_]) -> list[list[int]]:
    adjacency: list[list[int]] = [[] for _ in range(n)]
    for a, b in e.tolist():
        adjacency[a].append(b)
        adjacency[b].append(a)
    done: set[tuple[int, int]] = set()
    comps: list[list[int]] = []
    for k in np.flatnonzero(independent).tolist():
        u, v = int(e[k, 0]), int(e[k, 1])
        if (min(u, v), max(u, v)) in done:
            continue
        game.gather(u, v, 2, 1)  # three pebbles pinned on the edge (always possible)
        floppy = [False] * n
        rigid = [False] * n
        rigid[u] = rigid[v] = True
        members = [u, v]
        in_comp = {u, v}
        frontier = [u, v]
        while frontier:  # a rigid component is connected: grow it through neighbours
            x = frontier.pop()
            for w in adjacency[x]:
                if w in in_comp or floppy[w]:
                    continue
                if rigid[w] or not game.can_free_pebble(w, u, v, floppy, rigid):
                    in_comp.add(w)
                    members.append(w)
                    frontier.append(w)
        for x in members:
            for y in adjacency[x]:
                if y in in_comp:
                    done.add((min(x, y), max(x, y)))
        comps.append(sorted(members))
    degree = np.bincount(e.reshape(-1), minlength=n) if e.size else np.zeros(n, dtype=np.int64)
    comps.extend([int(i)] for i in np.flatnonzero(degree == 0))
    comps.sort()
    return comps


def pebble_game(n_nodes: int, edges: npt.ArrayLike, *, components: bool = True) -> PebbleGameResult:
    """Run the (2,3) pebble game once; see :class:`PebbleGameResult`."""
    e = check_edges(n_nodes, edges)
    game, independent, in_circuit = _play(n_nodes, e)
    comps = _components(game, n_nodes, e, independent) if components else None
    return PebbleGameResult(
        n_nodes=n_nodes,
        independent=independent,
        in_circuit=in_circuit,
        rank=int(independent.sum()),
        components=comps,
    )


def generically_rigid(n_nodes: int, edges: npt.ArrayLike) -> bool:
    """Generic rigidity in the plane (Laman): the pebble-game rank is 2N - 3."""
    e = check_edges(n_nodes, edges)
    if n_nodes <= 1:
        return True
    if e.shape[0] < 2 * n_nodes - 3:
        return False
    return pebble_game(n_nodes, e, components=False).generically_rigid


def rigid_components(n_nodes: int, edges: npt.ArrayLike) -> list[list[int]]:
    """Maximal generically rigid subgraphs in the plane, as sorted lists of node indices.

    Every edge lies in exactly one component; two components share at most one node;
    isolated nodes are singleton components. The list is sorted.
    """
    comps = pebble_game(n_nodes, edges, components=True).components
    assert comps is not None
    return comps


def redundantly_rigid(n_nodes: int, edges: npt.ArrayLike) -> bool:
    """Generically rigid in the plane after removing any one edge."""
    e = check_edges(n_nodes, edges)
    if n_nodes <= 1:
        return True
    if e.shape[0] < 2 * n_nodes - 2:
        return False
    return pebble_game(n_nodes, e, components=False).redundantly_rigid


def globally_rigid(n_nodes: int, edges: npt.ArrayLike) -> bool:
    """Generic global rigidity in the plane.

    N <= 3: globally rigid iff complete (a point, a bar, a triangle). N >= 4: 3-connected
    and redundantly rigid (Jackson & Jordan 2005).
    """
    e = check_edges(n_nodes, edges)
    if n_nodes <= 3:
        return int(e.shape[0]) == n_nodes * (n_nodes - 1) // 2
    return redundantly_rigid(n_nodes, e) and is_three_connected(n_nodes, e)


def globally_rigid_from(n_nodes: int, n_edges: int, redundant: bool, three_connected: bool) -> bool:
    """:func:`globally_rigid` from already computed redundant rigidity and 3-connectivity."""
    if n_nodes <= 3:
        return n_edges == n_nodes * (n_nodes - 1) // 2
    return redundant and three_connected
