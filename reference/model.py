"""The kinematic tree in the project's convention (CONVENTIONS.md), as plain data; :mod:`reference.urdf` reads it.

A *body* is what the dynamics algorithms see: one per movable joint (plus the root link when the
base floats), with every link welded to it by `fixed` joints fused in. Every URDF *link* stays
addressable for kinematics through its body and its fixed pose in that body's frame.

Frames in names: ``T_a_b`` is the 4×4 pose of frame b in frame a; ``X_b_a`` the spatial motion
transform from a to b coordinates (see :mod:`reference.spatial`).
"""

from __future__ import annotations

import copy
import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from .spatial import inertia_parts, skew
from .tree import Tree

GRAVITY = np.array([0.0, 0.0, -9.81])
REVOLUTE, PRISMATIC, FLOATING = 0, 1, 2  # Model.joint_kind: how each joint moves its body (for the loops)

# the tree tables of the models alive, by their structure (parents, coordinates per joint): a model made
# by ``dataclasses.replace`` (the diagnosis changes one body's inertia at a time, ~5000 models in a
# default report) shares its original's tables instead of building them again (measured on talos_reduced:
# 0.87 -> 0.27 ms a model)
_TREES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


def _tree(parents: np.ndarray, dofs: np.ndarray) -> Tree:
    key = parents.tobytes() + dofs.tobytes()  # both of one length: the key splits one way only
    tree = _TREES.get(key)
    if tree is None:
        tree = _TREES[key] = Tree(parents, dofs)
    return tree


@dataclass(frozen=True)
class Joint:
    """A joint with coordinates: revolute, continuous, prismatic, or floating (the free joint).

    ``parent`` is the index of the parent body (-1: the world); the joint's child body has the same
    index as the joint. ``T_parent_joint`` is the joint frame at q = 0 in the parent body frame;
    the child body frame is the joint frame moved by the joint.
    """

    name: str
    type: str  # "revolute" | "prismatic" | "floating"; a URDF "continuous" joint is "revolute"
    urdf_type: str
    parent: int
    child_link: str
    T_parent_joint: np.ndarray
    axis: np.ndarray  # unit axis in the joint frame (unused for "floating")
    q_index: int
    v_index: int
    lower: float = -math.inf
    upper: float = math.inf

    @property
    def nq(self) -> int:
        return 7 if self.type == "floating" else 1

    @property
    def nv(self) -> int:
        return 6 if self.type == "floating" else 1

    @property
    def motion_subspace(self) -> np.ndarray:
        """S (6 × nv) in the child body frame: the body's spatial velocity is S q̇_joint."""
        if self.type == "revolute":
            return np.concatenate([self.axis, np.zeros(3)])[:, None]
        if self.type == "prismatic":
            return np.concatenate([np.zeros(3), self.axis])[:, None]
        # free joint: v = [linear, angular] in the body frame, spatial motion is [angular; linear]
        return np.block([[np.zeros((3, 3)), np.eye(3)], [np.eye(3), np.zeros((3, 3))]])


@dataclass(frozen=True)
class Mimic:
    joint: str
    mimicked: str
    multiplier: float
    offset: float


@dataclass
class Model:
    """A kinematic tree in the project's convention, ready for :mod:`reference` algorithms."""

    name: str
    path: str
    floating_base: bool
    root_link: str
    joints: list[Joint]  # project order; joint i moves body i
    body_inertia: np.ndarray  # (n_bodies, 6, 6) spatial inertia of each body about its origin
    links: dict[str, tuple[int, np.ndarray]]  # link -> (body, T_body_link); body -1 is the world
    mimic: list[Mimic] = field(default_factory=list)
    gravity: np.ndarray = field(default_factory=lambda: GRAVITY.copy())

    def __post_init__(self):
        self.nq = sum(j.nq for j in self.joints)
        self.nv = sum(j.nv for j in self.joints)
        n = len(self.joints)
        self.parents = np.array([j.parent for j in self.joints], dtype=int)
        #: λ, κ, ν and the tree levels every recursion walks (:mod:`reference.tree`)
        self.tree = _tree(self.parents, np.array([j.nv for j in self.joints], dtype=int))
        #: S of every velocity coordinate in its body's frame, (nv, 6): column c of the joint's S
        self.S_body = np.concatenate([j.motion_subspace.T for j in self.joints]) if n else np.zeros((0, 6))
        # (q index, v index) of each free joint; q and v indices of the one-coordinate joints (q̇ = v)
        self.free_joints = [(j.q_index, j.v_index) for j in self.joints if j.type == "floating"]
        self.scalar_q = np.array([j.q_index for j in self.joints if j.type != "floating"], dtype=int)
        self.scalar_v = np.array([j.v_index for j in self.joints if j.type != "floating"], dtype=int)
        self.T_parent_joint = np.array([j.T_parent_joint for j in self.joints]).reshape(n, 4, 4)
        self.axes = np.array([j.axis for j in self.joints]).reshape(n, 3)
        # R_parent_joint (1, a~, a~²) of every joint, (n, 9, 3): Rodrigues' formula for a revolute one
        R_pj, A = self.T_parent_joint[:, :3, :3], skew(self.axes)
        self.rodrigues_terms = np.stack([R_pj, R_pj @ A, R_pj @ A @ A], axis=-1).reshape(n, 9, 3)
        #: REVOLUTE, PRISMATIC or FLOATING per joint, and its first q coordinate
        self.joint_kind = np.array([("revolute", "prismatic", "floating").index(j.type) for j in self.joints], dtype=int)
        self.q_start = np.array([j.q_index for j in self.joints], dtype=int)
        self.body_mass, self.body_com, self.body_inertia_com = inertia_parts(self.body_inertia.reshape(n, 6, 6))

    def with_body_inertia(self, body_inertia: np.ndarray) -> Model:
        """This model with other bodies' spatial inertias, as ``dataclasses.replace`` would give it, but
        sharing the joints' tables instead of building them again (the diagnosis makes ~5000 such
        models a default report)."""
        out = copy.copy(self)
        out.body_inertia = body_inertia
        out.body_mass, out.body_com, out.body_inertia_com = inertia_parts(body_inertia.reshape(self.n_bodies, 6, 6))
        return out

    @property
    def n_bodies(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def link_names(self) -> list[str]:
        return list(self.links)

    @property
    def body_names(self) -> list[str]:
        return [j.child_link for j in self.joints]

    @property
    def leaf_links(self) -> list[str]:
        """The links of the leaf bodies (end effectors, feet, fingertips: where Jacobians matter)."""
        parents = set(self.parents.tolist())
        return [j.child_link for i, j in enumerate(self.joints) if i not in parents]

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"{self.name}: no joint {name!r}; joints are {self.joint_names}")

    def joints_moving_no_inertia(self) -> list[str]:
        """The joints whose column of M(q) is zero at every q, so that M(q) is singular at every q and
        forward dynamics is not defined: the joint's own body has no inertia along the joint's motion
        (``I_i S_i = 0``: massless, or a point mass on a revolute joint's axis) and every body below it
        none at all (a zero spatial inertia), so the subtree's composite inertia ``I_c S_i`` is zero
        whatever the joints below do. Exact zeros only: a tiny inertia makes M ill-conditioned, not
        singular. romeo.urdf: its 24 finger joints (LHand, LFinger12, …, RThumb3), whose links state
        mass 0 and a zero tensor."""
        n = self.n_bodies
        empty = ~self.body_inertia.reshape(n, 36).any(axis=1)
        empty_below = np.ones(n, dtype=bool)  # no inertia in any body strictly below
        for i in range(n - 1, -1, -1):  # depth-first order: a body comes after its parent
            if self.parents[i] >= 0:
                empty_below[self.parents[i]] &= empty_below[i] & empty[i]
        return [j.name for i, j in enumerate(self.joints)
                if empty_below[i] and not (self.body_inertia[i] @ j.motion_subspace).any()]

    @property
    def mass(self) -> float:
        """Total mass of the moving bodies (links welded to the world are excluded)."""
        return float(self.body_inertia[:, 5, 5].sum())


def __getattr__(name):
    """``from reference.model import URDFError`` keeps working: the reader moved to :mod:`reference.urdf`."""
    if name in ("URDFError", "URDFWarning"):
        from . import urdf

        return getattr(urdf, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
