"""The project's own reference (``reference/``) behind the engine interface: no conversion needed."""

from __future__ import annotations

import numpy as np

import reference as rd
from reference import integrators as schemes  # not to be confused with Engine.integrators
from reference.constraints import constrained_dynamics

from .base import Engine


class ReferenceEngine(Engine):
    name = "reference"
    known_traits: dict[str, str] = {}  # the reference itself
    integrators = tuple(schemes.INTEGRATORS)

    @staticmethod
    def version() -> str:
        from importlib.metadata import version

        return version("rbd-harness")

    converts = ("Nothing: the reference computes in the project's convention.",)

    def mass_matrix(self, q):
        return rd.crba(self.model, q)

    def bias(self, q, v):
        return rd.bias(self.model, q, v)

    def gravity(self, q):
        return rd.gravity(self.model, q)

    def inverse_dynamics(self, q, v, a):
        return rd.rnea(self.model, q, v, a)

    def forward_dynamics(self, q, v, tau):
        return rd.forward_dynamics(self.model, q, v, tau)

    def link_poses(self, q):
        return rd.link_poses(self.model, q)

    def jacobian(self, q, link, frame="world"):
        return rd.jacobian(self.model, q, link, frame=frame)

    def native_calls(self, q, v, a, tau, link=None):
        """The reference's own functions at one state (it has no other format: the same calls as the
        adapter's)."""
        m, link = self.model, self._native_link(link)
        return {
            "mass_matrix": lambda: rd.crba(m, q),
            "bias": lambda: rd.bias(m, q, v),
            "gravity": lambda: rd.gravity(m, q),
            "inverse_dynamics": lambda: rd.rnea(m, q, v, a),
            "forward_dynamics": lambda: rd.forward_dynamics(m, q, v, tau),
            "link_poses": lambda: rd.link_poses(m, q),
            "jacobian": lambda: rd.jacobian(m, q, link, frame="world"),
        }

    def to_engine_state(self, q, v):
        return np.asarray(q, float), np.asarray(v, float)

    # -- kinematic loops
    closure_options = {"kkt": "KKT solve (slide 9), J̇q̇ from the RNEA forward pass"}

    def constrained_forward_dynamics(self, q, v, tau, closure, baumgarte=None, option=None, dt=None):
        """:func:`reference.constraints.constrained_dynamics`' q̈ (slide 9); ``dt`` plays no part."""
        self._closure_option(option)
        self.check_links(closure.link_a, closure.link_b)
        return constrained_dynamics(self.model, q, v, tau, closure, *((0.0, 0.0) if baumgarte is None else baumgarte))[0]

    def simulate_closed(self, q0, v0, tau, dt, steps, closure, baumgarte=None, option=None, integrator=None):
        """The project's integrators over the KKT q̈ (Störmer–Verlet needs M and ∂L/∂q: not available here)."""
        self._closure_option(option)

        def dynamics(q, v, tau):
            return self.constrained_forward_dynamics(q, v, tau, closure, baumgarte)

        system = schemes.System(self.model, dynamics, np.asarray(tau, float))
        return schemes.simulate(system, q0, v0, dt, steps, self._integrator(integrator))

    def kinetic_energy(self, q, v):
        return float(rd.kinetic_energy(self.model, q, v))

    def potential_energy(self, q):
        return float(rd.potential_energy(self.model, q))

    def center_of_mass(self, q):
        return rd.center_of_mass(self.model, q)

    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """The project's integrators (:mod:`reference.integrators`) on the reference's dynamics."""
        system = schemes.reference_system(self.model, np.asarray(tau, float))
        return schemes.simulate(system, q0, v0, dt, steps, self._integrator(integrator))

    def body_parameters(self):
        from reference.spatial import inertia_parts

        mass, com, inertia = inertia_parts(self.model.body_inertia)
        return {name: {"mass": float(mass[i]), "com": com[i], "inertia": inertia[i]}
                for i, name in enumerate(self.model.body_names)}
