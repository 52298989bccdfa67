"""The engine interface: every adapter takes and returns states in the project's convention.

Each adapter (``harness/engines/<engine>.py``, importing only its own engine) converts at its
boundary: joint order by name, free-flyer coordinates and velocity frames, continuous joints,
gravity, and the parameters its importer adds (damping, armature, inertia from geometry). Nothing
downstream knows an engine's quirks. Conventions: CONVENTIONS.md.

Two import modes:
- ``aligned``: every engine gets the same dynamic parameters (the URDF's inertias, massless links
  explicit, no damping/armature/friction/mimic, geometry stripped), so differences are algorithmic;
- ``as_loaded``: the URDF loaded the way the engine's documentation suggests a user would.

Physics reaches an engine from the URDF (its own importer, or :func:`urdf_rigid_bodies`) and from
:data:`GRAVITY`, never from the reference's computed model, which adapters use for names and order
only (joint and link names, the convention's joint order): a mistake in the reference then shows as
a disagreement. Beyond the quantities, :class:`Engine` offers loop closures
(:meth:`~Engine.constrained_forward_dynamics`, :meth:`~Engine.simulate_closed`), the engine's own
coordinates (:meth:`~Engine.to_engine_state`), one link-name check and ``close``; the helpers every
adapter shares live here once: :func:`one_line`, :func:`native_output`, :func:`cross3`,
:func:`free_flyer_split`, :class:`CoordinateMap`.
"""

from __future__ import annotations

import ctypes
import os
import re
import sys
import tempfile
from collections.abc import Callable
from contextlib import contextmanager

import numpy as np

import reference as rd
from harness.urdf_prep import prepare_urdf
from reference.tree import as_index

MODES = ("aligned", "as_loaded")
# m/s², in world (CONVENTIONS.md): what every adapter gives its engine, never the reference's model's value
GRAVITY = np.array([0.0, 0.0, -9.81])


class EngineError(RuntimeError):
    """An engine cannot load a robot or compute something; the message names both and the reason."""

    def __init__(self, engine: str, robot: str, reason: str):
        self.engine, self.robot, self.reason = engine, robot, reason
        super().__init__(f"{engine}: {robot}: {reason}")


class Unsupported(EngineError):
    """The engine has no way to compute this quantity (reported as such, not as a failure)."""


class Engine:
    """Base class: the project-convention model (from the reference's URDF reader) and defaults."""

    name = "?"
    # the time-stepping schemes ``simulate`` accepts, its default first (none: it is unsupported)
    integrators: tuple[str, ...] = ()
    # what the adapter converts into the convention, one sentence each (the report lists them)
    converts: tuple[str, ...] = ()

    def __init__(self, urdf_path, floating_base: bool = False, mode: str = "aligned", robot: str | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
        self.urdf_path, self.floating_base, self.mode = str(urdf_path), floating_base, mode
        self.robot = robot or str(urdf_path).rsplit("/", 1)[-1].removesuffix(".urdf")
        # the project's joint order, links and coordinates, read once from the URDF
        self.model = rd.load_urdf(urdf_path, floating_base=floating_base)
        # what this adapter had to change or could not match, in words, for the report
        self.notes: list[str] = []
        # where the engine itself holds a large share of its worker's memory whatever is asked: why, in
        # words, with what the adapter measured (``harness check`` prints it beside the worker's peak)
        self.memory: str | None = None

    # -- the project's coordinates
    @property
    def joint_names(self) -> list[str]:
        return self.model.joint_names

    @property
    def link_names(self) -> list[str]:
        return self.model.link_names

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @staticmethod
    def version() -> str:
        raise NotImplementedError

    def prepared_urdf(self, **aligned):
        """The URDF this engine should read (:func:`harness.urdf_prep.prepare_urdf`): in aligned mode
        cleaned with the defaults plus ``aligned`` options, as loaded only without geometry."""
        if self.mode == "aligned":
            return prepare_urdf(self.urdf_path, **aligned)
        return prepare_urdf(self.urdf_path, strip_geometry=True, strip_joint_dynamics=False, strip_mimic=False)

    def error(self, reason: str, cls=EngineError) -> EngineError:
        return cls(self.name, self.robot, reason)

    def unsupported(self, what: str) -> Unsupported:
        return Unsupported(self.name, self.robot, f"{what} is not available from this engine")

    # -- quantities (one state each; q, v, a, tau in the project's convention)
    def mass_matrix(self, q):
        raise self.unsupported("the mass matrix")

    def bias(self, q, v):
        raise self.unsupported("the bias")

    def gravity(self, q):
        raise self.unsupported("the gravity vector")

    def inverse_dynamics(self, q, v, a):
        raise self.unsupported("inverse dynamics")

    def forward_dynamics(self, q, v, tau):
        raise self.unsupported("forward dynamics")

    def link_poses(self, q) -> dict[str, np.ndarray]:
        raise self.unsupported("link poses")

    def jacobian(self, q, link: str, frame: str = "world"):
        raise self.unsupported("frame Jacobians")

    def kinetic_energy(self, q, v) -> float:
        raise self.unsupported("kinetic energy")

    def potential_energy(self, q) -> float:
        raise self.unsupported("potential energy")

    def center_of_mass(self, q):
        raise self.unsupported("the centre of mass")

    def simulate(self, q0, v0, tau, dt: float, steps: int, integrator: str | None = None):
        """``(qs (steps+1, nq), vs (steps+1, nv))``: ``steps`` steps of ``dt`` from ``(q0, v0)`` under the
        constant generalized force ``tau`` and gravity, by the engine's own time stepping
        (``integrator``: one of :attr:`integrators`, default the first)."""
        raise self.unsupported("time stepping")

    def _integrator(self, integrator: str | None) -> str:
        """The integrator to use: ``integrator`` or the default; Unsupported if the engine has no such one."""
        name = integrator or (self.integrators[0] if self.integrators else None)
        if name not in self.integrators:
            raise self.error(f"integrator {name!r} is not available (this engine has: "
                             f"{', '.join(self.integrators) or 'none'})", Unsupported)
        return name

    # -- kinematic loops (seed slide 9): two links held together, φ(q) = p_a(q) - p_b(q) = 0
    # the ways this adapter can close a loop, {option: what it does}, its default first (none: unsupported)
    closure_options: dict[str, str] = {}

    def constrained_forward_dynamics(self, q, v, tau, closure, baumgarte=None, option: str | None = None,
                                     dt: float | None = None):
        """q̈ at ``(q, v, tau)`` with the loop ``closure`` held by the engine, gravity :data:`GRAVITY`.

        ``closure`` names the two links whose frame origins must coincide (a ball joint): anything with
        ``link_a``, ``link_b`` and ``axes`` (the world components constrained), such as
        :class:`reference.constraints.LoopClosure`. An exact solver gives slide 9's
        ``M q̈ + b = τ + Jᵀλ, J q̈ + J̇q̇ = -2α J q̇ - β² φ``, with ``baumgarte = (α, β)`` in 1/s (None: no
        stabilization; Unsupported where the engine has no such terms). ``option``: one of
        :attr:`closure_options` (None: the first). ``dt``: the time step the engine's constraint is tuned
        for; an engine that constrains velocities once per step (impulses) returns the ``(v⁺ - v) / dt``
        of one step of ``dt``. None: the engine's default."""
        raise self.unsupported("constrained forward dynamics")

    def simulate_closed(self, q0, v0, tau, dt: float, steps: int, closure, baumgarte=None, option: str | None = None,
                        integrator: str | None = None):
        """:meth:`simulate` (the same ``integrator`` names) with the loop ``closure`` held by the engine
        (arguments as in :meth:`constrained_forward_dynamics`). ``(q0, v0)`` must satisfy the closure:
        some engines keep the links' offset at the start as the joint's."""
        raise self.unsupported("time stepping with a loop closure")

    def closure_note(self, closure, option: str | None = None) -> str:
        """How this engine holds ``closure`` with ``option``, in words, for the report."""
        return self.closure_options[self._closure_option(option)]

    def _closure_option(self, option: str | None) -> str:
        """``option`` or the default; Unsupported if the engine has no such way of closing a loop."""
        name = option or next(iter(self.closure_options), None)
        if name not in self.closure_options:
            raise self.error(f"loop closure option {name!r} is not available (this engine has: "
                             f"{', '.join(self.closure_options) or 'none'})", Unsupported)
        return name

    def _refuse_baumgarte(self, baumgarte, instead: str) -> None:
        """Unsupported if Baumgarte gains are asked of an engine that corrects constraint errors ``instead``."""
        if baumgarte is not None:
            raise self.error(f"Baumgarte terms are not available ({instead})", Unsupported)

    def close(self) -> None:
        """Release what the engine holds outside Python (a connection, a native world); the default: nothing."""

    def check_links(self, *links: str) -> None:
        """EngineError naming the first of ``links`` that is not a link of this robot's URDF."""
        for link in links:
            if link not in self.model.links:
                raise self.error(f"no link {link!r}")

    def to_engine_state(self, q, v):
        """``(q, v)`` of the convention converted into the engine's own coordinates, as the engine's
        functions take them (for timing the engine's own calls, e.g. ``benchmarks/``)."""
        raise self.unsupported("the engine's own coordinates")

    def native_calls(self, q, v, a, tau, link: str | None = None) -> dict[str, Callable[[], object]]:
        """Zero-argument closures that compute each quantity at ``(q, v, a, tau)`` (the project's
        convention) by the engine's own API only: the state is converted into the engine's format once,
        here, and each closure makes the engine calls a user of that engine would make, state-setting
        included (writing the state into the engine's data, the engine's pipeline stages), and
        returns the engine's raw result (engine order, frames and layout; possibly a view into the
        engine's data). Timing them gives what the engine costs, without the adapter's conversions.

        Keys: ``mass_matrix``, ``bias``, ``gravity``, ``inverse_dynamics``, ``forward_dynamics``,
        ``link_poses`` (the engine's forward kinematics and reading every link frame) and ``jacobian``
        (world-aligned, of ``link``; default: the first leaf link, the one the report times). A missing
        key means the engine has no native equivalent; the default: none."""
        return {}

    def _native_link(self, link: str | None) -> str:
        """The Jacobian's link of :meth:`native_calls`: ``link``, or the first leaf link."""
        return self.model.leaf_links[0] if link is None else link

    def body_parameters(self) -> dict[str, dict]:
        """Per body (named by its URDF link): the engine's imported ``mass``, ``com`` (in the body's
        link frame) and ``inertia`` (about the com, link axes), for naming causes of disagreement; an
        engine that keeps a body's welded links apart may add theirs (``link_names``, ``link_mass``,
        ``link_com`` in each link's frame, ``link_inertia`` about it in link axes)."""
        raise self.unsupported("imported body parameters")


class CoordinateMap:
    """``v_engine = T v``: the linear map from the convention's velocity coordinates to an engine's, when
    it moves every coordinate to an index of its own (``T[index[k], k] = 1``) but the six of a free base,
    which a 6 × 6 ``block`` maps (``T[e:e+6, c:c+6] = block``, ``free = (c, e)``). Its products are taken
    by indexing, never with T itself (nv × nv: 200 MB at nv = 5000, and T @ M costs nv³); where T only
    renames coordinates in order (a fixed base whose joints the engine numbers as the convention does)
    they are views, no copies. ``size``: the engine's number of coordinates (iDynTree counts six for a
    fixed base too)."""

    def __init__(self, index, size: int, free: tuple[int, int] | None = None, block=None):
        self.index, self.size, self.free, self.block = np.asarray(index, dtype=int), size, free, block
        self._in_order = as_index(self.index) if block is None else self.index

    def with_block(self, block) -> CoordinateMap:
        """The same map with the free base's ``block`` (it moves with the base orientation)."""
        return CoordinateMap(self.index, self.size, self.free, block)

    def velocity(self, v) -> np.ndarray:
        """``T v``: the engine's coordinates of the convention's ``v`` (an acceleration, a force the engine takes)."""
        out = np.zeros(self.size)
        out[self.index] = v
        if self.block is not None:
            c, e = self.free
            out[e:e + 6] = self.block @ np.asarray(v)[c:c + 6]
        return out

    def force(self, x) -> np.ndarray:
        """``Tᵀ x``: the convention's generalized force of the engine's ``x`` (T⁻¹ where T is orthogonal)."""
        x = np.asarray(x)
        out = x[self.index]
        if self.block is not None:
            c, e = self.free
            out[c:c + 6] = self.block.T @ x[e:e + 6]
        return out

    def columns(self, A) -> np.ndarray:
        """``A T``: a matrix over the engine's coordinates (a Jacobian's columns) over the convention's."""
        if self.block is None:
            return A[..., self._in_order]
        out = A[..., self.index]
        c, e = self.free
        out[..., c:c + 6] = A[..., e:e + 6] @ self.block
        return out

    def congruence(self, M) -> np.ndarray:
        """``Tᵀ M T`` of a symmetric M over the engine's coordinates (a mass matrix)."""
        return self.columns(self.columns(M).swapaxes(-1, -2)).swapaxes(-1, -2)


def cross3(a, b) -> np.ndarray:
    """``a × b`` of two 3-vectors at the boundary (``np.cross`` costs ~15 µs a call, more than some
    engines' whole dynamics call; :func:`reference.spatial.cross` is for stacks)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def free_flyer_split(q, v=None):
    """``(p, quat_xyzw, v_lin_body, w_body)`` of the convention's free-flyer coordinates."""
    q = np.asarray(q, float)
    out = (q[:3], q[3:7] / np.linalg.norm(q[3:7]))
    if v is None:
        return out
    v = np.asarray(v, float)
    return out + (v[:3], v[3:6])


def urdf_rigid_bodies(path, root: str) -> dict[str, tuple[str, np.ndarray, tuple]]:
    """What a URDF itself says about its rigid bodies, read with yourdfpy (not through the reference's
    model, so that no computed physics is shared): ``{link: (head, T_head_link, (mass, com, inertia))}``
    with ``head`` the link the ``fixed`` joints weld it to (the nearest ancestor, or itself, whose parent
    joint moves; ``root`` for the root's group), ``T_head_link`` the composed fixed-joint origins and the
    link's ``<inertial>`` in its own frame (com, inertia about it in link axes; zeros if absent)."""
    import yourdfpy

    with native_output():  # yourdfpy prints its parser's fallbacks
        robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, build_collision_scene_graph=False,
                                   load_meshes=False, load_collision_meshes=False).robot
    children: dict[str, list] = {}
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint)
    links, out = {link.name: link for link in robot.links}, {}

    def inertial(link):
        el = link.inertial
        if el is None:
            return 0.0, np.zeros(3), np.zeros((3, 3))
        T = np.eye(4) if el.origin is None else np.asarray(el.origin, float)
        I = np.zeros((3, 3)) if el.inertia is None else np.asarray(el.inertia, float)
        return float(el.mass or 0.0), T[:3, 3], T[:3, :3] @ I @ T[:3, :3].T

    stack = [(root, root, np.eye(4))]
    while stack:
        name, head, T = stack.pop()
        out[name] = (head, T, inertial(links[name]))
        for joint in children.get(name, []):
            origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, float)
            stack.append((joint.child, head, T @ origin) if joint.type == "fixed" else (joint.child, joint.child,
                                                                                         np.eye(4)))
    return out


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (engines' messages span lines), for an EngineError's reason."""
    return " ".join(str(exc).split())


@contextmanager
def native_output(lines: list[str] | None = None):
    """Silence what native code writes to stdout and stderr (file descriptors 1 and 2) inside the block;
    with ``lines``, collect it there, one message a line, colour codes removed (DART's and urdfdom's
    messages, PyBullet's build banner)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as sink:
        saved = [os.dup(fd) for fd in (1, 2)]
        for fd in (1, 2):
            os.dup2(sink.fileno(), fd)
        try:
            yield
        finally:
            sys.stdout.flush()  # Python's buffered writes of the block go to the sink too
            sys.stderr.flush()
            libc.fflush(None)  # C stdio buffers stdout when it is not a terminal
            for fd, copy in zip((1, 2), saved):
                os.dup2(copy, fd)
                os.close(copy)
            if lines is not None:
                sink.seek(0)
                text = re.sub(r"\x1b\[[0-9;]*m", "", sink.read().decode(errors="replace"))
                lines += [" ".join(line.split()) for line in text.splitlines() if line.strip()]
