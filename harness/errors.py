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


def relative_error(a, b, axis=None):
    """``max |a - b| / max(max |a|, max |b|)`` (over ``axis``, default all): the largest difference
    relative to the larger magnitude of the two."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(np.abs(a).max(axis=axis), np.abs(b).max(axis=axis))
    return np.abs(a - b).max(axis=axis) / np.maximum(scale, 1e-300)
