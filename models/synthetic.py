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


def _rod(mass, length, axis=0, width=0.02) -> str:
    """The ``<inertial>`` of a thin square rod of ``length`` along link axis ``axis`` (0 x, 2 z),
    its centre of mass at the middle."""
    com, moments = np.zeros(3), np.full(3, mass * (length**2 + width**2) / 12)
    com[axis], moments[axis] = length / 2, mass * width**2 / 6
    return _inertial(mass, com, inertia=np.diag(moments))


def four_bar_urdf(ground=0.5, crank=0.2, coupler=0.5, rocker=0.4, masses=(0.5, 1.0, 0.8)) -> str:
    """A planar four-bar linkage in the world x-z plane (joints about -y, as the 2-link arm), cut
    open at the coupler-rocker pin: a tree for the URDF, closed by the equality constraint
    ``p(coupler_tip) = p(rocker_tip)`` (seed slide 9, a kinematic loop).

    The crank pivots at the base origin, the rocker at ``(ground, 0, 0)``; each bar lies along its
    link's x axis, a thin rod of the given mass (crank, coupler, rocker). The defaults are a
    Grashof crank-rocker (0.2 + 0.5 < 0.5 + 0.4): the crank turns all the way round."""
    rods = {"crank": crank, "coupler": coupler, "rocker": rocker}
    links = ['<link name="base"/>'] + [f'<link name="{n}">{_rod(m, rods[n])}</link>' for n, m in zip(rods, masses)]
    links += ['<link name="coupler_tip"/>', '<link name="rocker_tip"/>']
    joints = [_joint("crank_joint", "continuous", "base", "crank", axis=(0, -1, 0)),
              _joint("coupler_joint", "continuous", "crank", "coupler", xyz=(crank, 0, 0), axis=(0, -1, 0)),
              _joint("coupler_tip_joint", "fixed", "coupler", "coupler_tip", xyz=(coupler, 0, 0)),
              _joint("rocker_joint", "continuous", "base", "rocker", xyz=(ground, 0, 0), axis=(0, -1, 0)),
              _joint("rocker_tip_joint", "fixed", "rocker", "rocker_tip", xyz=(rocker, 0, 0))]
    return _robot("four_bar", links, joints)


def _arm(side, shoulder, lengths, masses) -> tuple[list[str], list[str]]:
    """One 3-dof arm of :func:`two_arms_urdf`: yaw about z at ``shoulder``, then pitch about y at
    the shoulder and the elbow; upper arm and forearm along x, the hand link at the forearm's end."""
    names = [f"{side}_{n}" for n in ("yaw", "upper", "fore", "hand")]
    links = [f'<link name="{names[0]}">{_inertial(masses[0], inertia=np.eye(3) * 1e-3)}</link>',
             f'<link name="{names[1]}">{_rod(masses[1], lengths[0])}</link>',
             f'<link name="{names[2]}">{_rod(masses[2], lengths[1])}</link>', f'<link name="{names[3]}"/>']
    joints = [_joint(f"{side}_yaw_joint", "continuous", "base", names[0], xyz=shoulder, axis=(0, 0, 1)),
              _joint(f"{side}_shoulder_joint", "continuous", names[0], names[1], axis=(0, 1, 0)),
              _joint(f"{side}_elbow_joint", "continuous", names[1], names[2], xyz=(lengths[0], 0, 0), axis=(0, 1, 0)),
              _joint(f"{side}_hand_joint", "fixed", names[2], names[3], xyz=(lengths[1], 0, 0))]
    return links, joints


def two_arms_urdf(spacing=0.5, left=((0.4, 0.35), (0.3, 1.2, 0.9)), right=((0.45, 0.3), (0.35, 1.0, 0.8))) -> str:
    """Two 3-D arms on a common base, ``spacing`` apart along y, holding hands (seed slide 9): a
    tree for the URDF, closed by the equality constraint ``p(left_hand) = p(right_hand)``.

    ``left``/``right`` are ``((upper arm, forearm lengths), (yaw, upper arm, forearm masses))``;
    the two arms differ a little so that nothing is symmetric by accident. With 6 joints and 3
    constraint rows the closed chain has 3 degrees of freedom."""
    links, joints = ['<link name="base"/>'], []
    for side, y, (lengths, masses) in (("left", spacing / 2, left), ("right", -spacing / 2, right)):
        arm_links, arm_joints = _arm(side, (0, y, 0), lengths, masses)
        links, joints = links + arm_links, joints + arm_joints
    return _robot("two_arms", links, joints)


def serial_chain_urdf(n_joints: int, length: float = 0.1, mass: float = 0.5, name: str = "serial_chain") -> str:
    """A serial chain of ``n_joints`` revolute joints (a deep tree for the reader: ``link0`` is the
    root, joint i about z for even i and y for odd i, ``length`` apart), each link a thin rod."""
    links = ['<link name="link0"/>'] + [f'<link name="link{i}">{_rod(mass, length)}</link>'
                                        for i in range(1, n_joints + 1)]
    joints = [_joint(f"joint{i}", "revolute", f"link{i - 1}", f"link{i}", xyz=(length if i > 1 else 0, 0, 0),
                     axis=(0, i % 2, 1 - i % 2), limits=(-3, 3)) for i in range(1, n_joints + 1)]
    return _robot(name, links, joints)
