"""The coupled system: checks in which the fluid matters."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import ParameterError
from fem_poroib.forces import HyperelasticForce, linear_elastic, neo_hookean
from fem_poroib.structures import Network
from fem_poroib.fluid import FluidCoupling
from fem_poroib.system import PoroelasticSystem


@pytest.fixture(scope="module")
def network():
    return Network(meshes.disk(MPI.COMM_WORLD, h=1 / 32))


def shear_wobble(net):
    """A non-radial deformation: its forces are not a gradient field, so the fluid moves."""
    net.set_displacement(lambda s: 0.01 * np.stack([np.sin(6 * s[:, 1]), np.sin(5 * s[:, 0])], axis=1))


@pytest.mark.parametrize("mu", [1.0, 0.1])
def test_fluid_power_equals_viscous_dissipation(network, mu):
    """Σ_k F̃_k·U_k (power the network puts into the fluid) = μ ∫ |∇u|² dx, computed spectrally.

    This ties the sign and scale of the Stokes solve and the adjointness of S and S* together at
    system level: a wrong sign, a missing 1/μ or a density spread instead of a force fails it.
    """
    fluid = FluidCoupling.build(32, mu=mu, comm=network.comm)
    system = PoroelasticSystem(network, [HyperelasticForce(network, neo_hookean(0.05, 0.05))], xi=1.0, fluid=fluid)
    shear_wobble(network)
    V = system.evaluate().copy()
    Ft = system.nodal_forces()
    U = V - Ft / (system.xi * network.dA[:, None])
    power = network.comm.allreduce(float(np.sum(Ft * U)), op=MPI.SUM)
    u = system.u_grid
    N, L = 32, 1.0
    k = 2 * np.pi * np.fft.fftfreq(N, d=L / N)
    uh = np.fft.fft2(u, axes=(1, 2)) / N**2  # Fourier coefficients
    k2 = k[:, None] ** 2 + k[None, :] ** 2
    dissipation = mu * L**2 * float(np.sum(k2 * np.abs(uh) ** 2))
    assert power > 0
    assert abs(power - dissipation) <= 1e-10 * dissipation
    network.set_displacement(lambda s: 0 * s)


def test_fluid_velocity_scales_with_inverse_viscosity(network):
    shear_wobble(network)
    speeds = []
    for mu in (1.0, 4.0):
        fluid = FluidCoupling.build(32, mu=mu, comm=network.comm)
        system = PoroelasticSystem(network, [HyperelasticForce(network, linear_elastic(0.05, 0.05))], 1.0, fluid)
        system.evaluate()
        speeds.append(np.abs(system.u_grid).max())
    assert abs(speeds[0] / speeds[1] - 4.0) < 1e-12 and speeds[0] > 0
    network.set_displacement(lambda s: 0 * s)


def test_fluid_coupling_takes_the_network_communicator(network):
    fluid = FluidCoupling.build(32, mu=1.0)  # no comm given
    PoroelasticSystem(network, [HyperelasticForce(network, neo_hookean(0.05, 0.05))], xi=1.0, fluid=fluid)
    assert fluid.transfer.comm is network.comm


def test_bad_drag_and_parameter_update(network):
    force = HyperelasticForce(network, neo_hookean(0.05, 0.05))
    with pytest.raises(ParameterError, match="^xi:"):
        PoroelasticSystem(network, [force], xi=0.0)
    with pytest.raises(ParameterError, match="^lambda_E:"):
        force.set_parameter("lambda_E", -1.0)
    force.set_parameter("mu_E", 0.07)
    with pytest.raises(ParameterError, match="^name:"):
        force.set_parameter("nu", 0.3)
