"""Helpers for every layer (adapters included): an exception as one line of a report or table, and
how far apart two arrays are, measured without an array of their size beside them."""

from __future__ import annotations

import numpy as np


def one_line(exc: BaseException) -> str:
    """``exc`` as one line: its message with whitespace collapsed, after its type's name, except for
    an engine's own error (``EngineError`` and its subclasses, found by name in the class's MRO so that
    this lowest layer imports nothing), whose message already names the engine, robot and reason."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if any(cls.__name__ == "EngineError" for cls in type(exc).__mro__):
        return text
    return f"{type(exc).__name__}: {text}"


def abs_max(x, axis=None):
    """``max |x|`` over ``axis`` (default all), as ``max(max x, -min x)``: no ``|x|`` array beside ``x``
    (200 MB for a 5000-link chain's mass matrix)."""
    return np.maximum(np.max(x, axis=axis), -np.min(x, axis=axis)) + 0.0  # + 0.0: no -0.0 where x is zero


# numbers of a difference taken at once (8 MB): a 5000-link chain's a - b was 200 MB in the CLI's process
BLOCK = 1 << 20


def abs_max_difference(a, b, axis=None):
    """``abs_max(a - b, axis)`` (``axis``: None, or every axis but the first: one maximum per sample)
    with ``a - b`` taken :data:`BLOCK` numbers at a time, never as a whole: rows of one sample at once."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size <= BLOCK or a.ndim < 2 or a.shape != b.shape or axis not in (None, tuple(range(1, a.ndim))):
        return abs_max(a - b, axis)
    if axis is None:
        return abs_max_difference(a, b, tuple(range(1, a.ndim))).max()
    rows = max(1, BLOCK // max(1, a[0, 0].size))
    return np.array([max(abs_max(x[j:j + rows] - y[j:j + rows]) for j in range(0, len(x), rows))
                     for x, y in zip(a, b)])


def max_row_sum(M):
    """Per matrix of the stack ``M`` (first axis) the induced max-norm ``‖M‖∞ = max_i Σ_j |M_ij|``,
    with ``|M|`` taken :data:`BLOCK` numbers at a time, never as a whole: rows of one matrix at once."""
    M = np.asarray(M, float)
    if M.size <= BLOCK:
        return np.abs(M).sum(axis=-1).max(axis=-1)
    rows = max(1, BLOCK // max(1, M.shape[-1]))
    return np.array([max(np.abs(m[j:j + rows]).sum(axis=-1).max() for j in range(0, len(m), rows)) for m in M])


def relative_error(a, b, axis=None, difference=None):
    """``max |a - b| / max(max |a|, max |b|)`` (over ``axis``, default all): the largest difference
    relative to the larger magnitude of the two, ``difference`` (:func:`abs_max_difference`) where
    the caller has it; no array of the size of ``a`` is made."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(abs_max(a, axis), abs_max(b, axis))
    difference = abs_max_difference(a, b, axis) if difference is None else difference
    return difference / np.maximum(scale, 1e-300)
