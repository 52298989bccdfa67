"""The robot catalog: every URDF shipped by example-robot-data, with a short name and a base type.

example-robot-data 6.x ships data only (no Python loader): its URDFs are under
``site-packages/cmeel.prefix/share/example-robot-data/robots/``. A robot's short name is its file
stem with ``_robot`` dropped (``ur5_robot.urdf`` -> ``ur5``), prefixed by its package where the stem
alone is ambiguous (``anymal_b/anymal`` and ``anymal_c/anymal``).
"""

from __future__ import annotations

import sysconfig
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

# Robots whose root link is meant to be fixed to the world; every other one gets a free-flyer root.
FIXED_BASE_PACKAGES = {
    "allegro_hand_description", "asr_twodof_description", "baxter_description", "double_pendulum_description",
    "finger_edu_description", "kinova_description", "panda_description", "so_arm_description",
    "ur_description", "xarm_description", "z1_description",
}
FIXED_BASE_FILES = {"talos_left_arm"}

# The default report: a spread of arms, legged robots and humanoids that runs in a few minutes.
DEFAULT_ROBOTS = ["double_pendulum", "ur5", "panda", "kinova", "z1", "solo12", "anymal_c", "hyq_no_sensors", "go1",
                  "talos_reduced", "romeo_small", "g1_29dof_rev_1_0"]


@dataclass(frozen=True)
class Robot:
    name: str
    path: Path
    floating_base: bool
    package: str

    @property
    def source(self) -> str:
        return f"example-robot-data: robots/{self.path.relative_to(robots_dir()).as_posix()}"


def robots_dir() -> Path:
    """The example-robot-data ``robots/`` folder of the running Python environment."""
    for key in ("purelib", "platlib"):
        d = Path(sysconfig.get_paths()[key]) / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if d.is_dir():
            return d
    raise FileNotFoundError("example-robot-data is not installed (pip install 'rbd-harness[robots]')")


def _short_name(path: Path) -> str:
    stem = path.stem.replace("-", "_")
    return stem[: -len("_robot")] if stem.endswith("_robot") else stem


@lru_cache(maxsize=1)
def catalog() -> dict[str, Robot]:
    """``{short name: Robot}`` for every URDF under :func:`robots_dir`, sorted by name."""
    root = robots_dir()
    paths = sorted(root.glob("*/*/*.urdf"))
    stems = [_short_name(p) for p in paths]
    out = {}
    for path, stem in zip(paths, stems):
        package = path.relative_to(root).parts[0]
        name = stem
        if stems.count(stem) > 1:  # ur3.urdf and ur3_robot.urdf; anymal.urdf of anymal_b and anymal_c
            full = path.stem.replace("-", "_")
            plain = [p for p, st in zip(paths, stems) if st == stem and p.stem.replace("-", "_") == stem]
            if full != stem:
                name = full
            elif len(plain) > 1:
                name = package.removesuffix("_description").removesuffix("_simple")
        fixed = package in FIXED_BASE_PACKAGES or path.stem in FIXED_BASE_FILES
        out[name] = Robot(name, path, not fixed, package)
    return dict(sorted(out.items()))


def get(name: str) -> Robot:
    """A catalog robot by short name; the error lists the valid names."""
    robots = catalog()
    if name not in robots:
        raise KeyError(f"unknown robot {name!r}; the catalog has: {', '.join(robots)}")
    return robots[name]
