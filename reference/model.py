"""The kinematic tree read from a URDF (with yourdfpy), in the project's convention (CONVENTIONS.md).

A *body* is what the dynamics algorithms see: one per movable joint (plus the root link when the
base floats), with every link welded to it by `fixed` joints fused in. Every URDF *link* stays
addressable for kinematics through its body and its fixed pose in that body's frame.

Frames in names: ``T_a_b`` is the 4×4 pose of frame b in frame a; ``X_b_a`` the spatial motion
transform from a to b coordinates (see :mod:`reference.spatial`).
"""

from __future__ import annotations

import io
import math
import warnings
from contextlib import redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lxml import etree

from .spatial import inertia_parts, motion_transform, skew, spatial_inertia
from .tree import Tree

GRAVITY = np.array([0.0, 0.0, -9.81])
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating")


class URDFError(ValueError):
    """A URDF this project cannot model; the message names the file, the element and the reason."""

    def __init__(self, path, element: str, reason: str):
        self.path, self.element, self.reason = str(path), element, reason
        super().__init__(f"{self.path}: {element}: {reason}")


class URDFWarning(UserWarning):
    """Something in a URDF that is kept as written but that a user (or an engine) may not expect."""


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
        self.tree = Tree(self.parents, np.array([j.nv for j in self.joints], dtype=int))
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
        # joints by type: (bodies, q indices) of the revolute and prismatic ones, free joints
        q_index = np.array([j.q_index for j in self.joints], dtype=int)
        for jtype in ("revolute", "prismatic", "floating"):
            idx = np.array([i for i, j in enumerate(self.joints) if j.type == jtype], dtype=int)
            setattr(self, jtype, (idx, q_index[idx]))
        self.body_mass, self.body_com, self.body_inertia_com = inertia_parts(self.body_inertia.reshape(n, 6, 6))

    @property
    def subtree(self) -> np.ndarray:
        """``subtree[k, i] = 1`` where body i is in ν(k), the subtree of body k. Dense (n × n), built on
        demand; the algorithms use :meth:`Tree.sum_over_subtrees` instead (O(n))."""
        out = np.zeros((self.n_bodies, self.n_bodies))
        for i, k in enumerate(self.parents):
            out[:, i] = 0.0 if k < 0 else out[:, k]
            out[i, i] = 1.0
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

    @property
    def mass(self) -> float:
        """Total mass of the moving bodies (links welded to the world are excluded)."""
        return float(self.body_inertia[:, 5, 5].sum())


# ------------------------------------------------------------------------------------ URDF reading


def _finite(path, element, name, value):
    if not np.all(np.isfinite(value)):
        raise URDFError(path, element, f"{name} is not finite: {np.asarray(value).tolist()}")


def _read_robot(path: Path):
    import yourdfpy

    if not path.is_file():
        raise URDFError(path, "<robot>", "cannot read: no such file")
    try:  # yourdfpy recovers from broken XML silently: check well-formedness first
        etree.parse(str(path), etree.XMLParser(recover=False))
    except (etree.XMLSyntaxError, OSError) as exc:
        raise URDFError(path, "<robot>", f"not well-formed XML: {exc}") from exc
    try:
        with redirect_stdout(io.StringIO()):  # yourdfpy prints parser fallbacks
            urdf = yourdfpy.URDF.load(
                str(path), build_scene_graph=False, build_collision_scene_graph=False,
                load_meshes=False, load_collision_meshes=False,
            )
    except KeyError as exc:  # yourdfpy's way of saying that an element lacks an attribute
        raise URDFError(path, "<robot>", f"cannot parse: a required attribute is missing: {exc}") from exc
    except Exception as exc:  # yourdfpy raises bare ValueError and XML errors
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise URDFError(path, "<robot>", f"cannot parse: {reason}") from exc
    return urdf.robot


def _link_inertia(path, link) -> np.ndarray:
    """Spatial inertia of one URDF link about the link origin (zero for a link with no <inertial>)."""
    element = f"link {link.name!r} <inertial>"
    inertial = link.inertial
    if inertial is None:
        return np.zeros((6, 6))
    mass = 0.0 if inertial.mass is None else float(inertial.mass)
    inertia = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, float)
    T = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin, float)
    _finite(path, element, "mass", mass)
    _finite(path, element, "inertia", inertia)
    _finite(path, element, "origin", T)
    if mass < 0:
        raise URDFError(path, element, f"negative mass {mass}")
    eig = np.linalg.eigvalsh(inertia)
    scale = max(1.0, float(np.abs(eig).max()))
    if eig.min() < -1e-12 * scale:
        raise URDFError(path, element, f"inertia is not positive semi-definite (eigenvalues {eig.tolist()})")
    if eig.min() >= 0 and eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        warnings.warn(
            f"{path}: {element}: principal moments {eig.tolist()} break the triangle inequality "
            "(no rigid body has them); kept as written, some engines refuse or change them",
            URDFWarning, stacklevel=4,
        )
    R, c = T[:3, :3], T[:3, 3]
    return spatial_inertia(mass, c, R @ inertia @ R.T)


def _check_tree(path, robot) -> str:
    """Validate the link/joint graph; return the root link's name."""
    links = [link.name for link in robot.links]
    if len(set(links)) != len(links):
        dup = next(n for n in links if links.count(n) > 1)
        raise URDFError(path, f"link {dup!r}", "defined twice")
    if not links:
        raise URDFError(path, "<robot>", "no <link> elements")
    parent_joint: dict[str, str] = {}
    for j in robot.joints:
        element = f"joint {j.name!r}"
        if j.type not in JOINT_TYPES:
            raise URDFError(path, element, f"unknown joint type {j.type!r} (supported: {', '.join(JOINT_TYPES)})")
        for role, name in (("parent", j.parent), ("child", j.child)):
            if name not in links:
                raise URDFError(path, element, f"{role} link {name!r} is not defined")
        if j.child in parent_joint:
            raise URDFError(path, element, f"link {j.child!r} is already the child of joint "
                            f"{parent_joint[j.child]!r} (a URDF is a tree: one parent per link)")
        parent_joint[j.child] = j.name
    roots = [n for n in links if n not in parent_joint]
    if not roots:
        raise URDFError(path, "<robot>", "no root link: the joints form a cycle")
    if len(roots) > 1:
        raise URDFError(path, "<robot>", f"{len(roots)} root links {roots[:4]}; a URDF tree has one")
    # links not reachable from the root sit on a cycle
    children: dict[str, list] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    seen, stack = set(), [roots[0]]
    while stack:
        n = stack.pop()
        seen.add(n)
        stack.extend(children.get(n, []))
    if len(seen) != len(links):
        cycle = sorted(set(links) - seen)
        raise URDFError(path, f"link {cycle[0]!r}", f"on a kinematic cycle with {cycle[1:4]}")
    return roots[0]


def _joint_axis(path, j) -> np.ndarray:
    element = f"joint {j.name!r} <axis>"
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, float)
    _finite(path, element, "axis", axis)
    n = np.linalg.norm(axis)
    if n < 1e-12:
        raise URDFError(path, element, f"axis {axis.tolist()} has zero length")
    if abs(n - 1.0) > 1e-6:
        warnings.warn(f"{path}: {element}: axis {axis.tolist()} is not unit length; normalized",
                      URDFWarning, stacklevel=4)
    return axis / n


def load_urdf(path, floating_base: bool = False) -> Model:
    """Read a URDF into a :class:`Model` (joint order, free joint, fusion: see CONVENTIONS.md).

    Raises :class:`URDFError` naming the file, the element and the reason for a malformed URDF.
    Geometry (meshes, ``package://`` URIs) is not read: dynamics needs none of it.
    """
    path = Path(path)
    robot = _read_robot(path)
    root = _check_tree(path, robot)
    link_by_name = {link.name: link for link in robot.links}
    children: dict[str, list] = {}
    for j in robot.joints:  # document order
        children.setdefault(j.parent, []).append(j)

    joints: list[Joint] = []
    inertias: list[np.ndarray] = []
    links: dict[str, tuple[int, np.ndarray]] = {}
    counts = {"q": 0, "v": 0}

    def add_joint(name, jtype, urdf_type, parent, child, T, axis, lower=-math.inf, upper=math.inf):
        joint = Joint(name, jtype, urdf_type, parent, child, T, axis, counts["q"], counts["v"], lower, upper)
        joints.append(joint)
        inertias.append(np.zeros((6, 6)))
        counts["q"] += joint.nq
        counts["v"] += joint.nv
        return len(joints) - 1

    def attach(link_name, body, T_body_link):
        links[link_name] = (body, T_body_link)
        if body >= 0:  # links welded to the world do not move: no dynamics
            inertias[body] += _transform_inertia(T_body_link, _link_inertia(path, link_by_name[link_name]))
        else:
            _link_inertia(path, link_by_name[link_name])  # still validated

    if floating_base:
        base = add_joint("root_joint", "floating", "floating", -1, root, np.eye(4), np.zeros(3))
        attach(root, base, np.eye(4))
    else:
        attach(root, -1, np.eye(4))

    def visit(link_name):  # depth first, children in document order
        body, T_body_link = links[link_name]
        for j in children.get(link_name, []):
            element = f"joint {j.name!r} <origin>"
            T_link_joint = np.eye(4) if j.origin is None else np.asarray(j.origin, float)
            _finite(path, element, "origin", T_link_joint)
            T_body_joint = T_body_link @ T_link_joint
            if j.type == "fixed":
                attach(j.child, body, T_body_joint)
            else:
                jtype = {"continuous": "revolute"}.get(j.type, j.type)
                axis = np.zeros(3) if jtype == "floating" else _joint_axis(path, j)
                lower, upper = -math.inf, math.inf
                if j.type in ("revolute", "prismatic") and j.limit is not None:
                    lower = -math.inf if j.limit.lower is None else float(j.limit.lower)
                    upper = math.inf if j.limit.upper is None else float(j.limit.upper)
                k = add_joint(j.name, jtype, j.type, body, j.child, T_body_joint, axis, lower, upper)
                attach(j.child, k, np.eye(4))
            visit(j.child)

    visit(root)

    mimic = [Mimic(j.name, j.mimic.joint, 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier),
                   0.0 if j.mimic.offset is None else float(j.mimic.offset))
             for j in robot.joints if j.mimic is not None]
    body_inertia = np.array(inertias) if inertias else np.zeros((0, 6, 6))
    model = Model(robot.name, str(path), floating_base, root, joints, body_inertia, links, mimic)
    for i in np.flatnonzero(model.subtree @ model.body_mass <= 0):
        warnings.warn(f"{path}: joint {joints[i].name!r}: moves no mass, so M(q) is singular",
                      URDFWarning, stacklevel=2)
    return model


def _transform_inertia(T_body_link: np.ndarray, I_link: np.ndarray) -> np.ndarray:
    """Express a spatial inertia about the link origin as one about the body origin (``Xᵀ I X``)."""
    X_link_body = motion_transform(T_body_link[:3, :3], T_body_link[:3, 3])
    return X_link_body.T @ I_link @ X_link_body
