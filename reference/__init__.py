"""rbd-harness reference: the seed's multi-joint kinematics and dynamics equations (numpy, and numba for the recursions).

Conventions (joint order, free-flyer coordinates, frames, gravity): CONVENTIONS.md.
"""

from .dynamics import (bias, coriolis, crba, forward_dynamics, gravity, kinetic_energy, mass_and_bias,
                       potential_energy, rnea)
from .kinematics import (center_of_mass, difference, integrate, jacobian, link_poses, neutral_configuration,
                         random_configuration, random_velocity)
from .model import GRAVITY, Joint, Mimic, Model
from .urdf import URDFError, URDFWarning, load_urdf

__all__ = [
    "GRAVITY", "Joint", "Mimic", "Model", "URDFError", "URDFWarning", "bias", "center_of_mass", "coriolis",
    "crba", "difference", "forward_dynamics", "gravity", "integrate", "jacobian", "kinetic_energy",
    "link_poses", "load_urdf", "mass_and_bias", "neutral_configuration", "potential_energy",
    "random_configuration", "random_velocity", "rnea",
]
