"""The network: nodal areas, input-order gathering, Jacobian checks, mesh quality."""

import numpy as np
import pytest
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.structures import Network


@pytest.fixture(scope="module")
def network():
    return Network(meshes.disk(MPI.COMM_WORLD, R=0.3, h=0.05))


def test_nodal_areas_are_one_third_of_adjacent_triangles(network):
    """dA_k = (1/3) Σ_{T ∋ k} |T| (eq. 33), computed here by hand from the cells."""
    s, cells = network.s_local, network.cells
    area = np.abs(meshes.signed_volumes(s, cells)) / 2
    dA = np.zeros(network.n_local)
    np.add.at(dA, cells.ravel(), np.repeat(area / 3, 3))
    if network.comm.size == 1:
        assert np.allclose(network.dA, dA, rtol=1e-13, atol=0)
    total = network.reference_volume
    assert abs(total - np.pi * 0.09) < 0.01 * np.pi * 0.09  # the polygon inscribed in the disk


def test_gather_is_input_ordered(network):
    s = network.gather(network.s)
    if network.comm.rank == 0:
        assert s.shape == (network.n_global, 2)
        # every node once: the gathered reference coordinates are distinct
        assert len(np.unique(np.round(s, 12), axis=0)) == network.n_global


def test_min_jacobian_detects_inversion(network):
    network.set_displacement(lambda s: 0.1 * (s - 0.5))
    assert abs(network.min_jacobian() - 1.21) < 1e-12  # uniform 10% stretch: J = 1.1²
    network.set_displacement(lambda s: np.stack([-2.0 * (s[:, 0] - 0.5), 0 * s[:, 1]], axis=1))
    assert abs(network.min_jacobian() + 1.0) < 1e-12  # mirror x -> 1 - x: every element inverted
    network.set_displacement(lambda s: np.full_like(s, np.nan))
    assert np.isnan(network.min_jacobian())
    network.set_displacement(lambda s: 0 * s)


def test_quality(network):
    q = network.quality()
    assert abs(q["edge_mean"] - 0.05) < 0.01
    assert q["edge_cv"] < 0.15
    assert q["min_angle_deg"] > 30


def test_capsule_quality():
    """gmsh's frontal-Delaunay capsule of Sec. 4.2: measured cv 0.088, smallest angle 38.7 degrees."""
    net = Network(meshes.capsule(MPI.COMM_WORLD, length=300, width=100, h=9.37))
    q = net.quality()
    assert abs(net.reference_volume - (200 * 100 + np.pi * 50**2)) < 0.01 * net.reference_volume
    assert q["edge_cv"] < 0.12 and q["min_angle_deg"] > 30
