"""The engine interface: every adapter takes and returns states in the project's convention.

Each adapter (``harness/engines/<engine>.py``, importing only its own engine) converts at its
boundary: joint order by name, free-flyer coordinates and velocity frames, continuous joints,
gravity, and the parameters its importer adds (damping, armature, inertia from geometry). Nothing
downstream knows an engine's quirks. Conventions: CONVENTIONS.md.

Two import modes:
- ``aligned``: every engine gets the same dynamic parameters (the URDF's inertias, massless links
  explicit, no damping/armature/friction/mimic, geometry stripped), so differences are algorithmic;
- ``as_loaded``: the URDF loaded the way the engine's documentation suggests a user would.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

import reference as rd
from harness.urdf_prep import prepare_urdf

MODES = ("aligned", "as_loaded")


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

    def __init__(self, urdf_path, floating_base: bool = False, mode: str = "aligned", robot: str | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
        self.urdf_path, self.floating_base, self.mode = str(urdf_path), floating_base, mode
        self.robot = robot or str(urdf_path).rsplit("/", 1)[-1].removesuffix(".urdf")
        # the project's joint order, links and coordinates, read once from the URDF
        self.model = rd.load_urdf(urdf_path, floating_base=floating_base)
        # what this adapter had to change or could not match, in words, for the report
        self.notes: list[str] = []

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
        link frame) and ``inertia`` (about the com, link axes), for naming causes of disagreement."""
        raise self.unsupported("imported body parameters")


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
