"""Engine adapters behind one interface (:class:`~harness.engines.base.Engine`), in the project's
convention. ``load(name, urdf_path, floating_base=False, mode="aligned")`` builds one."""

from __future__ import annotations

import importlib
import importlib.util
import os

from .base import GRAVITY, MODES, Engine, EngineError, Unsupported, one_line

# name -> (module, class, the engine's Python package)
ENGINES = {
    "reference": ("reference", "ReferenceEngine", "numpy"),
    "pinocchio": ("pinocchio", "PinocchioEngine", "pinocchio"),
    "mujoco": ("mujoco", "MujocoEngine", "mujoco"),
    "pybullet": ("pybullet", "PybulletEngine", "pybullet"),
    "dart": ("dart", "DartEngine", "dartpy"),
    "drake": ("drake", "DrakeEngine", "pydrake"),
    "idyntree": ("idyntree", "IdyntreeEngine", "idyntree"),
}


def _plugins() -> dict[str, tuple[str, str, str]]:
    """Adapters outside this package: ``RBD_HARNESS_ENGINES="name=package.module:Class,..."``."""
    out = {}
    for item in filter(None, os.environ.get("RBD_HARNESS_ENGINES", "").split(",")):
        name, _, target = item.partition("=")
        module, _, cls = target.partition(":")
        out[name.strip()] = (module.strip(), cls.strip(), module.strip().split(".")[0])
    return out


def registry() -> dict[str, tuple[str, str, str]]:
    return ENGINES | _plugins()


def engine_class(name: str) -> type[Engine]:
    engines = registry()
    if name not in engines:
        raise ValueError(f"unknown engine {name!r}; valid names: {', '.join(engines)}")
    module, cls, _ = engines[name]
    module = f"{__name__}.{module}" if name in ENGINES else module
    return getattr(importlib.import_module(module), cls)


def available() -> dict[str, str | None]:
    """``{engine: version}`` for every engine; None where its Python package is not installed."""
    out = {}
    for name, (_, _, package) in registry().items():
        if importlib.util.find_spec(package) is None:
            out[name] = None
            continue
        try:
            out[name] = engine_class(name).version()
        except Exception:  # an installed but broken engine: report it as missing
            out[name] = None
    return out


def load(name: str, urdf_path, floating_base: bool = False, mode: str = "aligned", robot: str | None = None) -> Engine:
    """An engine adapter for one URDF; q, v, τ in and out in the project's convention."""
    return engine_class(name)(urdf_path, floating_base=floating_base, mode=mode, robot=robot)


__all__ = ["ENGINES", "GRAVITY", "MODES", "Engine", "EngineError", "Unsupported", "available", "engine_class", "load",
           "one_line", "registry"]
