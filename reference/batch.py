"""One state or a batch: every public reference function takes ``(n,)`` or ``(B, n)`` states."""

from __future__ import annotations

import functools

import numpy as np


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
    the first state had none.
    """

    @functools.wraps(fn)
    def wrapper(model, *states, **kwargs):
        arrays = [s if isinstance(s, str) else np.asarray(s, dtype=float) for s in states]
        single = arrays[0].ndim == 1
        if single:
            arrays = [a if isinstance(a, str) else a[None] for a in arrays]
        out = fn(model, *arrays, **kwargs)
        return _first(out) if single else out

    return wrapper
