"""Adapters that fail on purpose, to test that the runner survives engines that crash or hang.

They wrap the reference (no real engine is imitated): one aborts the process like a segfaulting
C++ engine, one never returns, one raises on a single quantity, one writes a flood of warnings
(as DART does for every massless link) but is otherwise correct. Registered for the worker
processes through ``RBD_HARNESS_ENGINES``.
"""

from __future__ import annotations

import os
import time

from harness.engines.reference import ReferenceEngine


class CrashingEngine(ReferenceEngine):
    name = "crashing"

    def mass_matrix(self, q):
        os.abort()


class HangingEngine(ReferenceEngine):
    name = "hanging"

    def __init__(self, *args, **kwargs):
        time.sleep(3600)


class NoisyEngine(ReferenceEngine):
    name = "noisy"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        os.write(2, b"warning: a link has zero mass\n" * 20000)  # 600 kB, more than any pipe buffer


class BiasedEngine(ReferenceEngine):
    """Correct but for a constant added to the bias: the comparison must flag it."""

    name = "biased"

    def bias(self, q, v):
        return super().bias(q, v) + 1e-3

    def gravity(self, q):
        raise RuntimeError("gravity exploded")


PLUGINS = ",".join(f"{c.name}=tests.fault_engines:{c.__name__}" for c in (CrashingEngine, HangingEngine, NoisyEngine, BiasedEngine))
