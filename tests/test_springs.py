"""The lattice-spring model (Sec. 2.2, App. A) against an independent link sum, finite differences and the continuum."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import ParameterError
from fem_poroib.forces import HyperelasticForce, SpringForce, linear_elastic, neo_hookean
from fem_poroib.structures import Network
from helpers import max_force_error

LAM = 0.05


@pytest.fixture(scope="module")
def network():
    return Network(meshes.disk(MPI.COMM_WORLD, R=0.3, h=0.03))


def link_table(net):
    """Every link once, from the cells, with the paper's d_ij and k_ij (eq. 28), computed here by hand."""
    c = net.cells
    pairs = np.sort(np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]]), axis=1)
    pairs = np.unique(pairs, axis=0)
    s, dA = net.s_local, net.dA_local
    d = np.linalg.norm(s[pairs[:, 0]] - s[pairs[:, 1]], axis=1)
    k = 8 * LAM / (3 * d) * (dA[pairs[:, 0]] + dA[pairs[:, 1]]) / 2
    return pairs, d, k


def link_energy(net, pairs, d, k):
    X = net.s_local + net.q_local
    length = np.linalg.norm(X[pairs[:, 0]] - X[pairs[:, 1]], axis=1)
    return np.sum(k * d / 2 * ((length - d) / d) ** 2)  # eq. 22 summed over links (eq. 24)


def wobble(net, amp=3e-3):
    net.set_displacement(lambda s: 0.05 * (s - 0.5) + amp * np.stack([np.sin(9 * s[:, 1]), np.cos(7 * s[:, 0])], 1))


def test_energy_equals_link_sum(network):
    if network.comm.size > 1:
        pytest.skip("the hand-made link table is serial")
    spring = SpringForce(network, LAM)
    wobble(network)
    ref = link_energy(network, *link_table(network))
    assert abs(spring.energy() - ref) <= 1e-12 * ref


def test_forces_are_finite_differences_of_link_energy(network):
    """Nodal spring forces (eqs. 25-26) = −∂/∂X_i of the independently summed link energy."""
    if network.comm.size > 1:
        pytest.skip("serial finite differences")
    spring = SpringForce(network, LAM)
    wobble(network)
    F = spring.compute().copy()
    table = link_table(network)
    nodes = np.random.default_rng(2).choice(network.n_owned, 15, replace=False)
    assert max_force_error(lambda: link_energy(network, *table), network.q_local, F, nodes, eps=1e-7) < 1e-7


def test_compiled_forces_equal_the_energy_derivative(network):
    """The compiled eq. (26) forces equal −∂E/∂X assembled from the UFL link energy, to rounding."""
    spring = SpringForce(network, LAM)
    wobble(network)
    fast = spring.compute().copy()
    ref = spring.compute_from_energy().copy()
    assert np.abs(fast - ref).max() <= 1e-12 * np.abs(ref).max()


def test_eq26_link_force(network):
    """A single stretched link: the force on X_i is −k (|v| − d)/d · v/|v| (eq. 26)."""
    if network.comm.size > 1:
        pytest.skip("serial")
    spring = SpringForce(network, LAM)
    network.set_displacement(lambda s: 0 * s)
    i = int(np.argmin(np.linalg.norm(network.s - 0.5, axis=1)))  # an interior node
    network.q_local[i] = [1e-4, -2e-4]
    F = spring.compute()
    pairs, d, k = link_table(network)
    X = network.s_local + network.q_local
    expect = np.zeros(2)
    for (a, b), dab, kab in zip(pairs, d, k):
        if i in (a, b):
            j = b if a == i else a
            v = X[i] - X[j]
            expect += -kab * (np.linalg.norm(v) - dab) / dab * v / np.linalg.norm(v)
    assert np.allclose(F[i], expect, rtol=1e-10, atol=0)


@pytest.mark.parametrize("h, tol", [(0.03, 0.03), (0.015, 0.015)])
def test_continuum_energy_per_area(h, tol):
    """Small homogeneous dilation and shear (App. A.1, A.2): spring, linear and neo-Hookean energies agree.

    The spring energy falls short by the boundary links' share, O(h/R): measured ratios 0.976 (h = 0.03)
    and 0.989 (h = 0.015), for dilation and shear alike.
    """
    net = Network(meshes.disk(MPI.COMM_WORLD, R=0.3, h=h))
    spring = SpringForce(net, LAM)
    lin = HyperelasticForce(net, linear_elastic(LAM, LAM))
    nh = HyperelasticForce(net, neo_hookean(LAM, LAM))
    g = 1e-4
    for name, q in [("dilation", lambda s: g * (s - 0.5)),
                    ("shear", lambda s: np.stack([g * (s[:, 1] - 0.5), 0 * s[:, 0]], 1))]:
        net.set_displacement(q)
        area = net.reference_volume
        W_lin = lin.energy() / area
        exact = 2 * g**2 * (LAM + LAM) if name == "dilation" else LAM * g**2 / 2  # eqs. A.24, A.15
        assert abs(W_lin / exact - 1) < 1e-12
        assert abs(nh.energy() / area / exact - 1) < 1e-3  # O(g) nonlinearity
        assert abs(spring.energy() / area / exact - 1) < tol


def test_lambda_not_mu_refused(network):
    with pytest.raises(ParameterError, match="mu_E: the spring model represents only mu_E = lambda_E"):
        SpringForce(network, 0.05, mu_E=0.07)
    with pytest.raises(ParameterError, match="lambda_E"):
        SpringForce(network, -1.0)
