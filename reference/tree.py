"""The kinematic tree's tables, built once per model (Featherstone, *Rigid Body Dynamics
Algorithms* (RBDA), §4.1.2: the parent array λ, supports κ, subtrees ν).

Bodies are numbered so that ``parent[i] < i`` (the project's depth-first joint order), the world
is ``-1``. Every table here is O(n) or O(nv), so a 5000-link chain needs no n × n table: the
passes of :mod:`reference.dynamics` loop over the bodies in that order (a forward pass, root first:
``x_i = x_λ(i) + …``, sums over the supports κ(i)) or in reverse (a backward pass, leaves first:
``x_λ(i) += x_i``, sums over the subtrees ν(i)); :meth:`Tree.sum_over_subtrees` is the backward sum
in numpy, one tree level at a time.

A joint with several velocity coordinates (the free joint) is, for the coordinate tables, a chain
of one-coordinate joints with massless bodies in between (RBDA §4.4): ``dof_parent`` is that
expanded tree, which is what the mass matrix's walk towards the root needs.
"""

from __future__ import annotations

from functools import cached_property
from typing import NamedTuple

import numpy as np


def as_index(idx: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive indices as a slice (a view, no gather copy), anything else unchanged."""
    idx = np.asarray(idx, dtype=int)
    if idx.size and idx[0] >= 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class Level(NamedTuple):
    """The bodies at one depth of the tree and their parents (one level of a recursion)."""

    bodies: slice | np.ndarray
    parents: slice | np.ndarray
    # the same (body, parent) pairs split so that no parent repeats within a group: a backward sum
    # ``x[parents] += x[bodies]`` over one group adds every child (fancy-index += would drop repeats)
    sibling_groups: tuple[tuple[slice | np.ndarray, slice | np.ndarray], ...]


class Tree:
    """λ, κ and ν of a kinematic tree with ``len(parent)`` bodies and ``sum(dofs)`` coordinates."""

    def __init__(self, parent: np.ndarray, dofs: np.ndarray):
        #: λ(i): the parent body of body i (-1: the world)
        self.parent = np.asarray(parent, dtype=int).reshape(-1)
        n = self.parent.size
        #: number of velocity coordinates of each body's joint
        self.dofs = np.asarray(dofs, dtype=int).reshape(n)
        if np.any(self.parent >= np.arange(n)):
            raise ValueError("bodies must be numbered so that parent[i] < i")
        #: depth of each body: 0 for a body attached to the world
        self.depth = np.zeros(n, dtype=int)
        for i in range(n):
            self.depth[i] = 0 if self.parent[i] < 0 else self.depth[self.parent[i]] + 1
        #: the bodies by depth, root level first (each level's parents are in the level before)
        self.levels: list[Level] = [self._level(np.flatnonzero(self.depth == d))
                                    for d in range(int(self.depth.max()) + 1 if n else 0)]
        #: first velocity coordinate of each body's joint (its coordinates are contiguous)
        self.dof_start = np.concatenate([[0], np.cumsum(self.dofs)[:-1]]).astype(int) if n else np.zeros(0, int)
        #: the body each velocity coordinate moves
        self.dof_body = np.repeat(np.arange(n), self.dofs)
        #: λ over coordinates: the coordinate just before c on the path from the root (-1: none)
        nv = int(self.dofs.sum())
        self.dof_parent = np.arange(nv) - 1
        first = self.dof_start[self.dofs > 0]
        body_first = self.dof_body[first]
        last_of_parent = np.array([self.last_dof(self.parent[i]) for i in body_first], dtype=int)
        self.dof_parent[first] = last_of_parent

    def _level(self, bodies: np.ndarray) -> Level:
        parents = self.parent[bodies]
        rank = np.zeros(bodies.size, dtype=int)  # rank of each body among its siblings in this level
        seen: dict[int, int] = {}
        for k, p in enumerate(parents.tolist()):
            rank[k] = seen.get(p, 0)
            seen[p] = rank[k] + 1
        groups = tuple((as_index(bodies[rank == r]), as_index(parents[rank == r])) for r in range(rank.max() + 1))
        return Level(as_index(bodies), as_index(parents), groups)

    @property
    def n(self) -> int:
        return self.parent.size

    def last_dof(self, body: int) -> int:
        """The last velocity coordinate of ``body``'s joint (-1 for the world)."""
        return -1 if body < 0 else int(self.dof_start[body] + self.dofs[body] - 1)

    def support(self, body: int) -> np.ndarray:
        """κ(body) as coordinates: every coordinate on the path from the root to ``body``, root first."""
        out, c = [], self.last_dof(body)
        while c >= 0:
            out.append(c)
            c = self.dof_parent[c]
        return np.array(out[::-1], dtype=int)

    @cached_property
    def dof_ancestors(self) -> list[np.ndarray]:
        """``dof_ancestors[c]``: the coordinates strictly above c on its path, nearest first
        (λ(c), λ(λ(c)), …): the sparsity pattern of row c of M and of its factor (*RBDA* §6.5).
        Views into :attr:`packed`'s ``row`` (no copy: a 5000-link chain has 12.5 million of them)."""
        start, row, _ = self.packed
        return [row[start[c] + 1:start[c] + size] for c, size in enumerate(self.packed_sizes)]

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M's sparsity pattern as a packed list, column by column: ``(start, row, col)`` with
        ``start[d]`` the first entry of column d, whose entries are ``M[c, d]`` for c = d,
        λ(d), λ(λ(d)), … (``dof_ancestors``), so entry ``start[d] + t`` is the t-th coordinate up
        from d; ``row``, ``col`` the (c, d) of every entry. O(Σ depth): what M has that is not zero
        (below the diagonal it is the transpose). ``row`` and ``col`` are int32 while they fit (half
        the memory, and faster to index with: 100 MB instead of 200 MB on a 5000-link chain)."""
        sizes, start, total = self.packed_sizes, self.packed_start, self.packed_entries
        index = np.int32 if total < 2**31 else np.intp
        row = np.empty(total, dtype=index)
        for d, p in enumerate(self.dof_parent.tolist()):  # column d: d, then column λ(d)'s coordinates
            row[start[d]] = d
            if p >= 0:
                row[start[d] + 1:start[d] + sizes[d]] = row[start[p]:start[p] + sizes[p]]
        return start, row, np.repeat(np.arange(sizes.size, dtype=index), sizes)

    @cached_property
    def packed_entries(self) -> int:
        """How many entries :attr:`packed` has (Σ over the coordinates of 1 + the coordinates above)."""
        return int(self.packed_sizes.sum())

    @cached_property
    def packed_start(self) -> np.ndarray:
        """:attr:`packed`'s ``start`` alone (what filling and reading the packed entries needs, without
        the ``row`` and ``col`` of every entry)."""
        sizes = self.packed_sizes
        return np.cumsum(sizes) - sizes

    @cached_property
    def packed_sizes(self) -> np.ndarray:
        """Entries of each column of :attr:`packed`: 1 + the coordinates above it."""
        sizes = np.ones(self.dof_parent.size, dtype=int)
        for c, p in enumerate(self.dof_parent.tolist()):
            if p >= 0:
                sizes[c] += sizes[p]
        return sizes

    def supports(self) -> np.ndarray:
        """``supports[i, c]``: coordinate c is in κ(i), it moves body i. Dense (n × nv): for the
        explicit form ``M = Jᵀ D J`` only (:mod:`reference.explicit`); no recursion uses it."""
        out = np.zeros((self.n, self.dof_body.size), dtype=bool)
        for i in range(self.n):
            out[i] = False if self.parent[i] < 0 else out[self.parent[i]]
            out[i, self.dof_start[i]:self.dof_start[i] + self.dofs[i]] = True
        return out

    def sum_over_subtrees(self, x: np.ndarray) -> np.ndarray:
        """In place, leaves first: ``x_λ(i) += x_i``, so ``x_i`` becomes ``Σ_{k ∈ ν(i)} x_k``."""
        for level in reversed(self.levels[1:]):
            for bodies, parents in level.sibling_groups:
                x[parents] += x[bodies]
        return x
