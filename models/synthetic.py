"""Synthetic robots written as URDF: closed-form test cases and seeded random kinematic trees.

- :func:`pendulum_urdf`: one revolute link, a point-ish mass at distance l (plus an inertia).
- :func:`two_link_arm_urdf`: the seed's planar 2-link arm (slide 10) with point masses at the
  elbow and the tip, moving in the world x-z plane (gravity along -z plays the seed's -y).
- :func:`random_tree_urdf`: a random tree with every joint type, rotated joint frames, unit axes in
  random directions, full inertia tensors (physically valid), branching, fixed joints and massless
  links, for property tests.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")


def _fmt(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.atleast_1d(v))


def _inertial(mass, com=(0, 0, 0), rpy=(0, 0, 0), inertia=np.zeros((3, 3))) -> str:
    I = np.asarray(inertia, float)
    return (f'<inertial><origin xyz="{_fmt(com)}" rpy="{_fmt(rpy)}"/><mass value="{mass:.17g}"/>'
            f'<inertia ixx="{I[0, 0]:.17g}" ixy="{I[0, 1]:.17g}" ixz="{I[0, 2]:.17g}" iyy="{I[1, 1]:.17g}" '
            f'iyz="{I[1, 2]:.17g}" izz="{I[2, 2]:.17g}"/></inertial>')


def _joint(name, jtype, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=(0, 0, 1), limits=None) -> str:
    limit = f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="100" velocity="10"/>' if limits else ""
    ax = f'<axis xyz="{_fmt(axis)}"/>' if jtype != "fixed" else ""
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>{ax}{limit}</joint>')


def _robot(name, links, joints) -> str:
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(links + joints) + "\n</robot>\n"


def pendulum_urdf(mass=1.0, length=0.5, inertia_com=0.01) -> str:
    """A pendulum about the world -y axis, horizontal (along +x) at θ = 0; the com at ``length``."""
    links = ['<link name="base"/>',
             f'<link name="bob">{_inertial(mass, (length, 0, 0), inertia=np.eye(3) * inertia_com)}</link>']
    return _robot("pendulum", links, [_joint("hinge", "continuous", "base", "bob", axis=(0, -1, 0))])


def two_link_arm_urdf(m1=1.0, m2=0.7, l1=0.6, l2=0.4) -> str:
    """The seed's 2-link arm: joints about -y, point masses m1 at the elbow and m2 at the tip.
    The masses sit at the origins of link ``elbow`` and link ``tip`` (fixed joints), the links
    between are massless."""
    links = ['<link name="base"/>', '<link name="upper"/>', '<link name="lower"/>',
             f'<link name="elbow">{_inertial(m1)}</link>', f'<link name="tip">{_inertial(m2)}</link>']
    joints = [_joint("shoulder", "continuous", "base", "upper", axis=(0, -1, 0)),
              _joint("elbow_mass", "fixed", "upper", "elbow", xyz=(l1, 0, 0)),
              _joint("elbow", "continuous", "upper", "lower", xyz=(l1, 0, 0), axis=(0, -1, 0)),
              _joint("tip_mass", "fixed", "lower", "tip", xyz=(l2, 0, 0))]
    return _robot("two_link_arm", links, joints)


def random_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """A full inertia tensor a rigid body can have: principal moments of a random box, rotated."""
    sides = rng.uniform(0.05, 0.5, 3)
    moments = mass / 12 * np.array([sides[1] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[2] ** 2,
                                    sides[0] ** 2 + sides[1] ** 2])
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ np.diag(moments) @ Q.T


def random_tree_urdf(rng: np.random.Generator, n_links: int = 8, p_fixed: float = 0.2,
                     p_massless: float = 0.1, name: str = "random_tree") -> str:
    """A random kinematic tree of ``n_links`` links (link0 is the root).

    Each new link hangs from a random earlier one (branching), through a joint of a random type
    (fixed with probability ``p_fixed``), a random origin with random rpy, and a random unit axis;
    a link is massless with probability ``p_massless``, else it has a random mass, a com offset and
    a full rotated inertia (its inertial origin also has random rpy). The root always has mass.
    """
    parents = [int(rng.integers(0, i)) for i in range(1, n_links)]
    has_child = set(parents)
    links, joints = [], []
    for i in range(n_links):
        # a massless link only where something heavier hangs below it: otherwise M(q) is singular
        if i in has_child and i > 0 and rng.uniform() < p_massless:
            links.append(f'<link name="link{i}"/>')
        else:
            mass = rng.uniform(0.2, 3.0)
            links.append(f'<link name="link{i}">'
                         f'{_inertial(mass, rng.uniform(-0.2, 0.2, 3), rng.uniform(-np.pi, np.pi, 3), random_inertia(rng, mass))}'
                         "</link>")
        if i == 0:
            continue
        jtype = "fixed" if rng.uniform() < p_fixed else str(rng.choice(["revolute", "continuous", "prismatic"]))
        axis = rng.normal(size=3)
        limits = (-2.5, 2.5) if jtype == "revolute" else ((-0.5, 0.5) if jtype == "prismatic" else None)
        joints.append(_joint(f"joint{i}", jtype, f"link{parents[i - 1]}", f"link{i}", rng.uniform(-0.5, 0.5, 3),
                             rng.uniform(-np.pi, np.pi, 3), axis / np.linalg.norm(axis), limits))
    return _robot(name, links, joints)


def write(urdf: str, path) -> Path:
    """Write a URDF string to ``path`` (folders created) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(urdf)
    return path
