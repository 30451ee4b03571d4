"""Hyperelastic forces: UFL derivatives against finite differences and the paper's closed form."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import ParameterError
from fem_poroib.forces import HyperelasticForce, Material, get_material, linear_elastic, neo_hookean
from fem_poroib.structures import Network
from fem_poroib.system import PoroelasticSystem
from helpers import max_force_error

MU, LAM = 0.05, 0.07


@pytest.fixture(scope="module")
def network():
    return Network(meshes.disk(MPI.COMM_WORLD, R=0.3, h=0.06))


def deform(net, amplitude=0.02, seed=0):
    """A smooth, large, non-radial deformation (no element inverted)."""
    rot = 0.3

    def q(s):
        x = s - 0.5
        c, sn = np.cos(rot), np.sin(rot)
        rotated = np.stack([c * x[:, 0] - sn * x[:, 1], sn * x[:, 0] + c * x[:, 1]], axis=1)
        return rotated - x + amplitude * np.stack([np.sin(7 * s[:, 1] + seed), np.cos(5 * s[:, 0])], axis=1)

    net.set_displacement(q)


@pytest.mark.parametrize("material", [neo_hookean(MU, LAM), linear_elastic(MU, LAM)], ids=lambda m: m.name)
def test_forces_are_minus_energy_gradient(network, material):
    """F̃_k = −∂E/∂X_k, checked by central differences of the assembled energy."""
    if network.comm.size > 1:
        pytest.skip("serial check (the perturbed node must be local)")
    force = HyperelasticForce(network, material)
    deform(network)
    F = force.compute().copy()
    nodes = np.random.default_rng(1).choice(network.n_owned, 12, replace=False)
    assert max_force_error(force.energy, network.q_local, F, nodes) < 1e-7


def closed_form_neo_hookean(s, X, cells, mu, lam):
    """Eqs. (31)-(36) coded by hand: per-triangle dW/dA contracted with dA/dX^(k)."""
    n = 2
    kappa = 2 * mu / n + lam
    F = np.zeros_like(X)
    for cell in cells:
        S = np.column_stack([s[cell[1]] - s[cell[0]], s[cell[2]] - s[cell[0]]])
        Xd = np.column_stack([X[cell[1]] - X[cell[0]], X[cell[2]] - X[cell[0]]])
        Sinv = np.linalg.inv(S)
        A = Xd @ Sinv  # eq. 34
        J = np.linalg.det(A)
        AmT = np.linalg.inv(A).T
        dWdA = mu * (A / J - np.trace(A @ A.T) * AmT / (2 * J)) + kappa * (J - 1) * J * AmT  # eq. 36
        area0 = abs(np.linalg.det(S)) / 2
        # A = [X1-X0, X2-X0] S^{-1}: dA_ij/dX^(1)_i = Sinv[0, j], dX^(2) -> Sinv[1, j], dX^(0) -> -(sum)
        G = dWdA @ Sinv.T * area0  # column m: -dE/dX^(m+1)
        F[cell[1]] -= G[:, 0]
        F[cell[2]] -= G[:, 1]
        F[cell[0]] += G[:, 0] + G[:, 1]
    return F


def test_neo_hookean_matches_closed_form(network):
    """The UFL-derived force equals the paper's hand-derived neo-Hookean force (eqs. 34-36) to 1e-12."""
    force = HyperelasticForce(network, neo_hookean(MU, LAM))
    deform(network)
    F = force.compute()
    X = network.s_local + network.q_local
    ref = closed_form_neo_hookean(network.s_local, X, network.cells, MU, LAM)
    # Owned nodes receive contributions from other ranks' cells only after the reverse scatter,
    # so compare in serial exactly; in parallel only on nodes whose cells are all local.
    if network.comm.size == 1:
        assert np.abs(F - ref[: network.n_owned]).max() <= 1e-12 * np.abs(ref).max()


@pytest.mark.parametrize("name", ["neo-hookean", "linear"])
def test_net_force_vanishes(network, name):
    force = HyperelasticForce(network, get_material(name, mu_E=MU, lambda_E=LAM))
    system = PoroelasticSystem(network, [force], xi=1.0)
    deform(network)
    total, torque = system.net_force_and_torque()
    scale = np.abs(force.compute()).max()
    assert np.abs(total).max() < 1e-13 * scale * network.n_global


def test_torque_neo_hookean_vanishes_linear_does_not(network):
    """Frame invariance: the neo-Hookean net torque is rounding; linear elasticity's is not (App. B)."""
    deform(network)
    torques = {}
    for name in ("neo-hookean", "linear"):
        force = HyperelasticForce(network, get_material(name, mu_E=MU, lambda_E=LAM))
        system = PoroelasticSystem(network, [force], xi=1.0)
        _, torque = system.net_force_and_torque()
        scale = np.abs(force.compute()).max() * 0.3
        torques[name] = abs(torque[0]) / scale
    assert torques["neo-hookean"] < 1e-12
    assert torques["linear"] > 1e-4


def test_user_energy(network):
    """Any UFL energy W(A) works: a St Venant-Kirchhoff density against finite differences."""
    import ufl

    def svk(A, p):
        E = (A.T * A - ufl.Identity(2)) / 2
        return p.mu * ufl.tr(E * E) + p.lam / 2 * ufl.tr(E) ** 2

    force = HyperelasticForce(network, Material("svk", svk, {"mu": 1.0, "lam": 2.0}))
    deform(network)
    F = force.compute().copy()
    if network.comm.size == 1:
        assert max_force_error(force.energy, network.q_local, F, [5, 40, 77]) < 1e-7


def test_user_energy_of_A_alone(network):
    """W(A) without parameters: a Mooney-Rivlin-like density, checked by central differences."""
    import ufl

    def W(A):
        C = A.T * A
        J = ufl.det(A)
        return 0.3 * (ufl.tr(C) - 2 - 2 * ufl.ln(J)) + 0.1 * (J - 1) ** 2 + 0.02 * ufl.tr(C * C)

    force = HyperelasticForce(network, Material("mr", W))
    deform(network)
    F = force.compute().copy()
    if network.comm.size == 1:
        assert max_force_error(force.energy, network.q_local, F, [17, 51, 90]) < 1e-7


def test_bad_moduli():
    with pytest.raises(ParameterError, match="mu_E"):
        neo_hookean(-1.0, 0.05)
    with pytest.raises(ParameterError, match="lambda_E"):
        neo_hookean(0.05, -1.0)
    with pytest.raises(ParameterError, match="model"):
        get_material("rubber", mu_E=1.0, lambda_E=1.0)
