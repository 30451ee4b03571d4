"""The whole method in 3-D at small size: a neo-Hookean ball relaxing in a 16³ periodic Stokes grid."""

import numpy as np
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.forces import HyperelasticForce, neo_hookean
from fem_poroib.stepping import Simulation
from fem_poroib.reference import RadialExact, RadialProblem, normalized_errors, radial_displacement_field
from fem_poroib.structures import Network
from fem_poroib.fluid import FluidCoupling
from fem_poroib.system import PoroelasticSystem


def test_ball_relaxes_like_the_spherical_reference():
    N = 16
    problem = RadialProblem(dim=3)
    net = Network(meshes.ball(MPI.COMM_WORLD, R=problem.R, h=1.0 / N))
    net.set_displacement(lambda s: problem.a * (s - 0.5))
    force = HyperelasticForce(net, neo_hookean(problem.mu_E, problem.lambda_E))
    system = PoroelasticSystem(net, [force], xi=problem.xi, fluid=FluidCoupling.build(N, mu=1.0, dim=3))
    sim = Simulation(system)
    sim.advance_to(0.05)
    ref = radial_displacement_field(RadialExact(problem), net.s, (0.5, 0.5, 0.5), sim.t)
    err = normalized_errors(net.q_owned, ref, net.dA, problem.q_max, comm=net.comm)
    # measured: L2 = 9.1e-3, Linf = 3.7e-2 at N = 16 (4.0e-3, 8.8e-3 at N = 24)
    assert err["L2"] < 1.5e-2 and err["Linf"] < 6e-2
    total, torque = system.net_force_and_torque()
    scale = np.abs(system.nodal_forces()).max()
    assert np.abs(total).max() < 1e-12 * scale and np.abs(torque).max() < 1e-12 * scale


def test_negative_bulk_modulus_refused_in_3d():
    """λ_E = −0.04 with μ_E = 0.05 is fine in 2-D (κ = μ + λ > 0) but not in 3-D (κ = 2μ/3 + λ < 0)."""
    import pytest

    from fem_poroib.errors import ParameterError

    net = Network(meshes.ball(MPI.COMM_WORLD, h=0.15))
    with pytest.raises(ParameterError, match="lambda_E: .*3-D"):
        HyperelasticForce(net, neo_hookean(0.05, -0.04))
