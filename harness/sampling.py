"""The one state sampler: every engine, experiment and test evaluates the same seeded states."""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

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


def read_model(path, floating_base: bool = False):
    """The reference's reading of the URDF at ``path`` (:func:`reference.load_urdf`, its warnings not
    shown: the engines' tasks report what matters), kept for the last file read while that file is
    unchanged (same size and modification time): one process checking a URDF (the CLI's validation,
    the runner's state count, the verdicts' states) reads it once, not three times (3 s and 120 MB
    each at 5000 links). A URDF the reader refuses raises its :class:`reference.URDFError` each time."""
    try:
        stat = os.stat(path)
    except OSError:  # the reader names the problem in its own words
        return _read(path, floating_base)
    key = (str(Path(path).resolve()), bool(floating_base), stat.st_mtime_ns, stat.st_size)
    if key not in _LAST_MODEL:
        model = _read(path, floating_base)  # a refusal raises here, keeping nothing
        _LAST_MODEL.clear()
        _LAST_MODEL[key] = model
    return _LAST_MODEL[key]


_LAST_MODEL: dict = {}  # {(resolved path, floating base, mtime, size): model} of the last URDF read_model read


def _read(path, floating_base: bool):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return rd.load_urdf(path, floating_base)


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


# a task's sampled values (every quantity at every state, float64) are kept within this: its worker holds
# and writes them, and the parent reads every engine's. A mass matrix is nv² numbers: at nv = 5000 one
# state's is 200 MB, so a robot that large is compared on fewer states than asked (said with the reason)
SAMPLE_BYTES = 256 * 2**20


def bytes_per_state(model) -> int:
    """What one state's values of every quantity take (float64): the mass matrix, the leaf links'
    Jacobians, every link's pose, the vectors and scalars."""
    nv, links = model.nv, len(model.link_names)
    return 8 * (nv * nv + 6 * nv * len(model.leaf_links) + 12 * links + 4 * nv + 6)


def states_within(model, requested: int) -> tuple[int, str | None]:
    """``(n, why)``: the number of states a task of ``model`` samples, ``requested`` unless one state's
    values (:func:`bytes_per_state`) times that exceed :data:`SAMPLE_BYTES` (then as many as fit, at
    least one), and why it is fewer (``None`` when it is not)."""
    per = bytes_per_state(model)
    n = max(1, min(requested, SAMPLE_BYTES // per))
    if n >= requested:
        return requested, None
    return n, (f"{n} of the {requested} requested states: one state's values take {per / 2**20:.0f} MB (a mass "
               f"matrix of {model.nv}² entries), and a task's are kept within {SAMPLE_BYTES >> 20} MB "
               "(harness.sampling.SAMPLE_BYTES)")


def stacked(states: list[State]) -> State:
    """The states as one batch: each field stacked, ``(B, n)``."""
    return State(*(np.array([getattr(s, f) for s in states]) for f in ("q", "v", "a", "tau")))
