"""One Python environment per pinned engine version, so that ``mujoco==4.0.1`` and ``mujoco==4.1.0``
can run side by side (issue 10).

An engine *spec* is ``name`` (the engine of the running environment) or ``name==version`` (that
version, in its own environment). ``ensure_env(engine, version)`` creates, once, a virtual
environment under the cache folder (``$RBD_HARNESS_ENV_CACHE``, default
``~/.cache/rbd-harness/envs``; one folder ``<engine>-<version>-py<XY>`` per spec and Python) with a
standard tool (``uv venv`` + ``uv pip`` when ``uv`` is on the PATH, else ``python -m venv`` + pip).
It holds the engine's package at that version, the worker's runtime dependencies with the project's
own version ranges (``numpy``, ``scipy``, ``numba``, ``yourdfpy``, ``lxml``, ``packaging``), and the project itself as a
``.pth`` file pointing at this checkout, so a worker runs the parent's code
(``<env python> -m harness.worker TASK.json``). The environment's marker file, written last, records
the spec, the requirements (the dependency hash) and the installed versions: a later call with the
same requirements reuses the environment without running the installer; a folder without a valid
marker (an interrupted build) or with other requirements is removed and built again. A lock file
serializes builds of one spec between processes.

A version outside the adapter's ``supported_versions`` (a PEP 440 specifier, a class attribute of
each adapter) is refused with that range; a version the installer cannot install is refused with
the installer's reason. Both raise :class:`EnvError`, one line.
"""

from __future__ import annotations

import ast
import fcntl
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import Requirement
from packaging.specifiers import InvalidSpecifier, SpecifierSet
from packaging.version import InvalidVersion, Version

from harness import engines

CACHE_VAR = "RBD_HARNESS_ENV_CACHE"
PROJECT = "rbd-harness"
# what ``python -m harness.worker`` imports besides the engine (the project's runtime dependencies
# the worker needs; matplotlib is the report's)
WORKER_DEPS = ("numpy", "scipy", "numba", "yourdfpy", "lxml", "packaging")
MARKER = "rbd-harness-env.json"
PTH = "rbd_harness_checkout.pth"
ROOT = Path(__file__).resolve().parent.parent  # the checkout: harness/, reference/, models/
INSTALL_TIMEOUT = 1800.0


class EnvError(ValueError):
    """A spec that cannot get an environment; the message (one line) names the spec and the reason."""


@dataclass(frozen=True)
class EngineSpec:
    engine: str
    version: str | None = None  # None: the engine of the running environment

    @property
    def label(self) -> str:
        """The row and column label of this engine everywhere (``mujoco==4.0.1``, ``pinocchio``)."""
        return f"{self.engine}=={self.version}" if self.version else self.engine


def parse_spec(text: str) -> EngineSpec:
    """``"mujoco==4.0.1"`` -> ``EngineSpec("mujoco", "4.0.1")``; ``"mujoco"`` -> ``EngineSpec("mujoco")``.
    Only exact pins name a version (a range would make the label ambiguous)."""
    name, sep, version = text.strip().partition("==")
    name, version = name.strip(), version.strip()
    if any(c in name + version for c in "<>=!~, "):
        raise EnvError(f"{text.strip()}: only an exact version can be pinned (name==1.2.3)")
    if name not in engines.registry():
        raise EnvError(f"{text.strip()}: unknown engine {name!r}; valid names: {', '.join(engines.registry())}")
    if not sep:
        return EngineSpec(name)
    try:
        Version(version)
    except InvalidVersion:
        raise EnvError(f"{text.strip()}: {version!r} is not a version (PEP 440)") from None
    return EngineSpec(name, version)


def _adapter_attribute(engine: str, attribute: str):
    """A class attribute of the engine's adapter (a literal), read from its source: the running
    environment need not have that engine installed (its versions live in their own environments).
    None when the adapter does not set it."""
    module, cls, _ = engines.registry()[engine]
    found = importlib.util.find_spec(f"{engines.__name__}.{module}" if engine in engines.ENGINES else module)
    for node in ast.walk(ast.parse(Path(found.origin).read_text())):
        if isinstance(node, ast.ClassDef) and node.name == cls:
            for stmt in node.body:
                if isinstance(stmt, ast.Assign) and any(isinstance(t, ast.Name) and t.id == attribute
                                                        for t in stmt.targets):
                    return ast.literal_eval(stmt.value)
    return None


def supported_versions(engine: str) -> SpecifierSet:
    """The adapter's ``supported_versions`` (PEP 440)."""
    text = _adapter_attribute(engine, "supported_versions")
    if text is None:
        raise EnvError(f"{engine}: the adapter states no supported_versions, so no version can be pinned")
    try:
        return SpecifierSet(text)
    except InvalidSpecifier as exc:
        raise EnvError(f"{engine}: the adapter's supported_versions is invalid: {exc}") from None


def install_constraints(engine: str, version: str) -> list[str]:
    """The adapter's ``install_constraints`` that apply to ``version``: ``{version range:
    [requirement, ...]}``, for dependencies the engine's own package metadata leaves too loose at
    some versions (stated in the adapter, recorded in the environment's marker)."""
    table = _adapter_attribute(engine, "install_constraints") or {}
    return [req for spec, reqs in table.items() if Version(version) in SpecifierSet(spec) for req in reqs]


def _project_requirements() -> list[Requirement]:
    try:
        return [Requirement(r) for r in importlib.metadata.requires(PROJECT) or []]
    except importlib.metadata.PackageNotFoundError:
        raise EnvError(f"{PROJECT} is not installed in this environment (pip install -e .)") from None


def distribution(engine: str) -> str:
    """The engine's package on the package index: the one the project's extra named after the
    engine installs (``pinocchio`` -> ``pin``, ``dart`` -> ``dartpy``)."""
    names = [r.name for r in _project_requirements() if r.marker and r.marker.evaluate({"extra": engine})]
    if len(names) != 1:
        raise EnvError(f"{engine}: no package to install (pyproject.toml has no extra {engine!r} naming one)")
    return names[0]


def requirements(spec: EngineSpec) -> list[str]:
    """What the environment of ``spec`` installs: the engine at its version, then the worker's
    dependencies with the project's ranges. Refuses a version outside the adapter's range."""
    if spec.version is None:
        raise EnvError(f"{spec.label}: no version to pin (the running environment's engine is used)")
    supported = supported_versions(spec.engine)
    if Version(spec.version) not in supported:
        raise EnvError(f"{spec.label}: refused: version {spec.version} is outside the range the "
                       f"{spec.engine} adapter supports ({supported})")
    deps = {r.name: str(r) for r in _project_requirements() if not r.marker}
    return [f"{distribution(spec.engine)}=={spec.version}", *install_constraints(spec.engine, spec.version),
            *(deps[name] for name in WORKER_DEPS)]


def default_cache_dir() -> Path:
    if os.environ.get(CACHE_VAR):
        return Path(os.environ[CACHE_VAR])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rbd-harness" / "envs"


def env_dir(spec: EngineSpec, cache_dir=None) -> Path:
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    return Path(cache_dir or default_cache_dir()) / f"{spec.engine}-{spec.version}-{tag}"


def _python(env: Path) -> Path:
    return env / "bin" / "python"


def read_marker(env: Path) -> dict | None:
    """The environment's marker (spec, requirements, dependency hash, tool, the engine's version and
    every installed package's, build time), or None when there is none: the build did not finish."""
    try:
        return json.loads((env / MARKER).read_text())
    except (OSError, ValueError):
        return None


def _deps_hash(reqs: list[str]) -> str:
    return hashlib.sha1("\n".join(reqs).encode()).hexdigest()[:12]


def ensure_env(engine: str, version: str, cache_dir=None, timeout: float = INSTALL_TIMEOUT) -> Path:
    """The environment folder of ``engine==version``: reused when its marker matches the current
    requirements, else (missing, interrupted or stale) built from scratch. Raises :class:`EnvError`."""
    spec = parse_spec(f"{engine}=={version}")
    reqs = requirements(spec)
    env = env_dir(spec, cache_dir)
    env.parent.mkdir(parents=True, exist_ok=True)
    with open(env.parent / f"{env.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another process building the same spec: wait for it
        marker = read_marker(env)
        if marker and marker.get("deps_hash") == _deps_hash(reqs) and _python(env).exists():
            _link_checkout(env, marker)
            return env
        if env.exists():
            shutil.rmtree(env)  # an interrupted build or other requirements
        try:
            _build(spec, env, reqs, timeout)
        except BaseException:
            shutil.rmtree(env, ignore_errors=True)
            raise
    return env


def python_for(engine: str, version: str, cache_dir=None) -> Path:
    """The interpreter that runs workers for ``engine==version`` (:func:`ensure_env` first)."""
    return _python(ensure_env(engine, version, cache_dir))


def worker_python(label: str, cache_dir=None) -> str:
    """The interpreter for ``python -m harness.worker`` of an engine spec: this process's for a plain
    name (``mujoco``), the pinned version's environment's for ``mujoco==4.1.0`` (built on first use)."""
    spec = parse_spec(label)
    return sys.executable if spec.version is None else str(python_for(spec.engine, spec.version, cache_dir))


def _installer() -> str:
    return "uv" if shutil.which("uv") else "pip"


def _run(cmd: list[str], spec: EngineSpec, what: str, timeout: float) -> str:
    """Run one step of the build; its output on success, else :class:`EnvError` with the tool's
    reason: its last ``ERROR``/``error`` line and the lines after it (uv's ``cause:``), or its last line."""
    try:
        proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise EnvError(f"{spec.label}: {what} did not finish in {timeout:.0f} s") from None
    if proc.returncode == 0:
        return proc.stdout
    lines = [line.strip() for line in (proc.stderr + "\n" + proc.stdout).splitlines() if line.strip()]
    starts = [i for i, line in enumerate(lines) if line.lower().startswith(("error:", "×"))]
    reason = " ".join(lines[starts[-1] if starts else -1:]) or f"exit code {proc.returncode}"
    raise EnvError(f"{spec.label}: {what} failed: {' '.join(reason.split())}")


def install(spec: EngineSpec, env: Path, reqs: list[str], timeout: float) -> str:
    """Create the virtual environment and install ``reqs`` into it; the tool used."""
    tool = _installer()
    if tool == "uv":
        _run(["uv", "venv", "--quiet", "--python", sys.executable, env], spec, "uv venv", timeout)
        _run(["uv", "pip", "install", "--quiet", "--python", _python(env), *reqs], spec, "uv pip install", timeout)
    else:
        _run([sys.executable, "-m", "venv", env], spec, "python -m venv", timeout)
        _run([_python(env), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *reqs],
             spec, "pip install", timeout)
    return tool


# run in a new environment: its engine's version through the adapter, and every installed package
_PROBE = ("import importlib.metadata as md, json; from harness import engines; "
          "print(json.dumps({{'engine_version': engines.engine_class({engine!r}).version(), "
          "'packages': {{d.metadata['Name']: d.version for d in md.distributions()}}}}))")


def _build(spec: EngineSpec, env: Path, reqs: list[str], timeout: float) -> None:
    t0 = time.perf_counter()
    tool = install(spec, env, reqs, timeout)
    site = _run([_python(env), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                spec, "locating site-packages", 60).strip()
    marker = {"spec": spec.label, "requirements": reqs, "deps_hash": _deps_hash(reqs), "tool": tool,
              "python": sys.version.split()[0], "pth": str(Path(site) / PTH)}
    _link_checkout(env, marker)
    # the adapter imports in the new environment and reports the version that was asked for
    out = _run([_python(env), "-c", _PROBE.format(engine=spec.engine)], spec, "importing the adapter", 300)
    probe = json.loads(out.strip().splitlines()[-1])
    if Version(probe["engine_version"]) != Version(spec.version):
        raise EnvError(f"{spec.label}: the environment's {spec.engine} reports version {probe['engine_version']}")
    marker |= probe | {"build_seconds": round(time.perf_counter() - t0, 1),
                       "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    tmp = env / f"{MARKER}.tmp"
    tmp.write_text(json.dumps(marker, indent=1))
    tmp.replace(env / MARKER)  # written last: its presence means the build finished


def _link_checkout(env: Path, marker: dict) -> None:
    """Point the environment at this checkout (a ``.pth`` file with its root), so the worker there
    is the code of the process that asks; rewritten only when another checkout used it last."""
    pth = Path(marker["pth"])
    if not pth.is_file() or pth.read_text().strip() != str(ROOT):
        tmp = pth.with_suffix(".tmp")
        tmp.write_text(f"{ROOT}\n")
        tmp.replace(pth)
