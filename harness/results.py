"""One task's result (robot × engine × mode): what the worker measured, or why there is nothing.

A :class:`TaskResult` writes and reads itself: ``<stem>.npz`` (the sampled values of every quantity)
and ``<stem>.json`` (everything else), the JSON last, so that its presence means the task completed.
Each file is written aside and renamed into place; the JSON carries the SHA-256 of both, and
:meth:`TaskResult.read` refuses (:class:`CorruptResult`, naming the file) an entry that does not match.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class CorruptResult(ValueError):
    """A stored result that is truncated, garbled or altered: its files do not match their checksum."""


def write_atomic(path: str, data: bytes) -> None:
    """``data`` at ``path``: written to a temporary file beside it, then renamed over it."""
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", prefix=".tmp-")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _checksum(body: dict, npz) -> str:
    """SHA-256 of the JSON body, then of the open NPZ file ``npz`` from its start, block by block (its
    arrays can be hundreds of MB: never a copy of them in memory)."""
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode())
    npz.seek(0)
    while block := npz.read(1 << 24):
        digest.update(block)
    return digest.hexdigest()


class ArrayFile:
    """``<stem>.npz`` (np.savez's layout: one ``.npy`` member per array) written aside, one array at a
    time as its values are known, so that a worker holds one quantity's values at once rather than
    every quantity's until the end (a 5000-link chain's mass matrix is 200 MB). Each member is
    compressed unless it exceeds :data:`STORED_BYTES`. :meth:`TaskResult.write` closes it, hashes it
    and renames it into place."""

    # sampled doubles hardly compress: zlib took 12 s for a 200 MB mass matrix; larger arrays are stored
    STORED_BYTES = 64 * 2**20

    def __init__(self, stem):
        fd, self.tmp = tempfile.mkstemp(dir=os.path.dirname(f"{stem}.npz") or ".", prefix=self.prefix(stem))
        self.file = os.fdopen(fd, "w+b")
        self.zip = zipfile.ZipFile(self.file, "w", allowZip64=True)

    @staticmethod
    def prefix(stem) -> str:
        """The name its file has until it is complete: a worker that crashes leaves it (:meth:`remove_partial`)."""
        return f".tmp-{os.path.basename(stem)}-"

    @classmethod
    def remove_partial(cls, stem) -> None:
        """Remove what a worker that crashed or hung wrote of ``stem``'s arrays (nothing else matches)."""
        for path in Path(os.path.dirname(f"{stem}.npz") or ".").glob(f"{cls.prefix(stem)}*"):
            path.unlink(missing_ok=True)

    def add(self, name: str, array) -> None:
        """``array`` as the member ``name`` (read back by ``np.load`` under that name)."""
        array = np.asanyarray(array)
        member = zipfile.ZipInfo(f"{name}.npy")
        member.compress_type = zipfile.ZIP_STORED if array.nbytes > self.STORED_BYTES else zipfile.ZIP_DEFLATED
        with self.zip.open(member, "w", force_zip64=True) as f:  # zip64 always, as np.savez (numpy gh-10776)
            np.lib.format.write_array(f, array, allow_pickle=False)

    def close(self):
        """The complete file, open, for hashing."""
        self.zip.close()
        return self.file


class StoredArrays(Mapping):
    """A result's arrays as :meth:`TaskResult.read` gives them where some are large: those up to
    :attr:`ArrayFile.STORED_BYTES` held, each larger one (stored uncompressed; a 5000-link chain's mass
    matrix, 200 MB) read from the file at each access and not kept, so that a process comparing several
    engines holds the pair it compares, not every engine's (the CLI held three mass matrices with Drake)."""

    def __init__(self, path, held: dict, large: list[str]):
        self.path, self._held, self._large = str(path), held, large

    def __getitem__(self, name):
        if name in self._held:
            return self._held[name]
        if name not in self._large:
            raise KeyError(name)
        with np.load(self.path) as z:
            return z[name]

    def __iter__(self):
        return iter([*self._held, *self._large])

    def __len__(self):
        return len(self._held) + len(self._large)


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
    peak_rss_mb: float | None = None  # the worker process's peak resident memory during the task
    memory: str | None = None  # the engine's own large allocation, as its adapter measured it (Engine.memory)
    seconds: float | None = None  # the task's wall time in its worker
    arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    cached: bool = False  # read back from an earlier run's files, not measured by this one

    @property
    def engine(self) -> str:
        return self.task["engine"]

    def failed_quantities(self) -> list[str]:
        return [q for q, s in self.quantities.items() if s["status"] == "error"]

    def write(self, stem, arrays: ArrayFile | None = None) -> None:
        """``<stem>.npz`` then ``<stem>.json`` with the checksum of both (each written aside, then renamed).
        The arrays go straight into the file (:class:`ArrayFile`: ``arrays``, where the worker wrote them
        as they came, and then :attr:`arrays`), then are hashed from it in blocks: no copy of them in memory."""
        body = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("arrays", "cached")}
        body = json.loads(json.dumps(body))  # as it will read back (tuples as lists)
        arrays = arrays or ArrayFile(stem)
        for name, values in self.arrays.items():
            arrays.add(name, values)
        with arrays.close() as f:
            checksum = _checksum(body, f)
        os.replace(arrays.tmp, f"{stem}.npz")
        write_atomic(f"{stem}.json", json.dumps({**body, "sha256": checksum}).encode())

    @classmethod
    def read(cls, stem) -> TaskResult:
        """The result :meth:`write` left at ``stem``; :class:`CorruptResult` if it is not intact."""
        path = Path(f"{stem}.json")
        try:
            body = json.loads(path.read_text())
            checksum = body.pop("sha256")
            npz = open(f"{stem}.npz", "rb")  # hashed, then read, through one handle: the same file
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise CorruptResult(f"{path}: unreadable ({type(exc).__name__}: {exc})") from exc
        with npz:
            try:
                intact = _checksum(body, npz) == checksum
            except (OSError, TypeError) as exc:
                raise CorruptResult(f"{path}: unreadable ({type(exc).__name__}: {exc})") from exc
            if not intact:
                raise CorruptResult(f"{path}: its content does not match its checksum (truncated or altered)")
            try:
                npz.seek(0)
                with np.load(npz) as z:
                    large = [k for k in z.files if z.zip.getinfo(f"{k}.npy").file_size > ArrayFile.STORED_BYTES]
                    held = {k: z[k] for k in z.files if k not in large}
                return cls(**body, arrays=StoredArrays(f"{stem}.npz", held, large) if large else held)
            except (OSError, ValueError, TypeError) as exc:
                raise CorruptResult(f"{path}: unreadable ({type(exc).__name__}: {exc})") from exc
