"""One task's result (robot × engine × mode): what the worker measured, or why there is nothing.

A :class:`TaskResult` writes and reads itself: ``<stem>.npz`` (the sampled values of every quantity)
and ``<stem>.json`` (everything else), the JSON last, so that its presence means the task completed.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class TaskResult:
    """``task``: the task's description (robot, urdf, engine, mode, samples, seed, quantities, timing).

    ``failure`` says why the engine produced nothing for the robot (it did not load, the worker
    crashed or hung); ``quantities`` maps each quantity to ``{"status": "ok" | "unsupported" | "error"}``
    with a ``reason`` where it is not ok. Timings (:mod:`harness.timing` statistics per quantity):
    through the adapter, of the engine's native calls, and of the reference in a batch."""

    task: dict
    failure: str | None = None
    quantities: dict[str, dict] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    version: str | None = None
    load_seconds: float | None = None
    leaf_links: list[str] = field(default_factory=list)
    body_parameters: dict | None = None
    body_parameters_error: str | None = None
    timings: dict = field(default_factory=dict)
    timings_native: dict = field(default_factory=dict)
    timings_batch: dict = field(default_factory=dict)
    traceback: str | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    cached: bool = False  # read back from an earlier run's files, not measured by this one

    @property
    def engine(self) -> str:
        return self.task["engine"]

    def failed_quantities(self) -> list[str]:
        return [q for q, s in self.quantities.items() if s["status"] == "error"]

    def write(self, stem) -> None:
        """``<stem>.npz`` then ``<stem>.json`` (atomically: written aside, then renamed)."""
        np.savez_compressed(f"{stem}.npz", **self.arrays)
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("arrays", "cached")}
        tmp = Path(f"{stem}.json.tmp")
        tmp.write_text(json.dumps(data))
        tmp.replace(f"{stem}.json")

    @classmethod
    def read(cls, stem) -> TaskResult:
        """The result :meth:`write` left at ``stem``."""
        data = json.loads(Path(f"{stem}.json").read_text())
        npz = Path(f"{stem}.npz")
        arrays = dict(np.load(npz)) if npz.is_file() else {}
        return cls(**data, arrays=arrays)
