"""The one state sampler: every engine, experiment and test evaluates the same seeded states."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import reference as rd


@dataclass(frozen=True)
class State:
    """One state in the project's convention (CONVENTIONS.md): configuration ``q`` (nq), velocity
    ``v`` (nv), acceleration ``a`` (nv) and the generalized force ``tau = ID(q, v, a)`` (nv)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray


def sample_states(model, n: int, seed: int) -> list[State]:
    """``n`` states, identical for every engine: q valid on the manifold
    (:func:`reference.random_configuration`), v and q̈ standard normal, and τ = ID(q, v, q̈) of the
    reference (RNEA), so forward dynamics should give q̈ back. Drawn state after state (the same
    states for a seed whatever ``n``), τ evaluated as one batch."""
    rng = np.random.default_rng(seed)
    q, v, a = np.zeros((n, model.nq)), np.zeros((n, model.nv)), np.zeros((n, model.nv))
    for i in range(n):
        q[i] = rd.random_configuration(model, rng)
        v[i], a[i] = rng.normal(size=(2, model.nv))
    tau = rd.rnea(model, q, v, a).reshape(n, model.nv)
    return [State(*x) for x in zip(q, v, a, tau)]


def stacked(states: list[State]) -> State:
    """The states as one batch: each field stacked, ``(B, n)``."""
    return State(*(np.array([getattr(s, f) for s in states]) for f in ("q", "v", "a", "tau")))
