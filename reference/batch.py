"""One state or a batch: every public reference function takes ``(n,)`` or ``(B, n)`` states."""

from __future__ import annotations

import functools

import numpy as np


# body-states per chunk of a batch: a large batch runs in chunks of ``8192 // n_bodies`` states (at least
# 64), so that the recursions' arrays (about twenty of shape (n, 6, chunk)) stay within a few MB of
# cache. Measured, RNEA per state over one Pinocchio call on talos_reduced (33 bodies): 4.7 at 1024
# states in one piece, 2.4 in chunks of 256; on panda (9 bodies) 1.6 either way.
BODY_STATES_PER_CHUNK = 8192


def _concatenate(outs: list):
    if isinstance(outs[0], dict):
        return {k: _concatenate([o[k] for o in outs]) for k in outs[0]}
    if isinstance(outs[0], tuple):
        return tuple(_concatenate(list(parts)) for parts in zip(*outs))
    return np.concatenate(outs)


def _first(out):
    if isinstance(out, dict):
        return {k: _first(v) for k, v in out.items()}
    if isinstance(out, tuple):
        return tuple(_first(v) for v in out)
    return out[0]


def batched(fn):
    """Run ``fn(model, *states)``, written for ``(B, n)`` arrays, on a single ``(n,)`` state too.

    The states are the positional array arguments after the model (a string, such as a link name,
    passes through); the output (an array, or a dict/tuple of arrays) loses its batch axis when
    the first state had none. A large batch runs in chunks (:data:`BODY_STATES_PER_CHUNK`).
    """

    @functools.wraps(fn)
    def wrapper(model, *states, **kwargs):
        arrays = [s if isinstance(s, str) else np.asarray(s, dtype=float) for s in states]
        single = arrays[0].ndim == 1
        if single:
            arrays = [a if isinstance(a, str) else a[None] for a in arrays]
        chunk = max(64, BODY_STATES_PER_CHUNK // max(model.n_bodies, 1))
        if arrays[0].shape[0] <= chunk:
            out = fn(model, *arrays, **kwargs)
        else:
            out = _concatenate([fn(model, *[a if isinstance(a, str) else a[i:i + chunk] for a in arrays], **kwargs)
                                for i in range(0, arrays[0].shape[0], chunk)])
        return _first(out) if single else out

    return wrapper
