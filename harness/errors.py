"""One helper for every layer (adapters included): an exception as one line of a report or table."""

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


def relative_error(a, b, axis=None):
    """``max |a - b| / max(max |a|, max |b|)`` (over ``axis``, default all): the largest difference
    relative to the larger magnitude of the two (one temporary array, ``a - b``)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(abs_max(a, axis), abs_max(b, axis))
    return abs_max(a - b, axis) / np.maximum(scale, 1e-300)
