"""The lattice-spring network of Sec. 2.2: central springs on the mesh edges, as an energy.

Also the mesh's links (edges) as the spring network and the active contraction see them.
"""

import numba
import numpy as np
import ufl
from dolfinx import fem

from .. import compat, meshes
from ..errors import ParameterError, check
from .energy import EnergyForce

__all__ = ["SpringForce", "network_links", "owned_links"]


class SpringForce(EnergyForce):
    """The lattice-spring network of Sec. 2.2 on the mesh edges, as an energy assembled by dolfinx.

    Link energy (eq. 22) e_ij = (k_ij d_ij / 2) ((|X_i − X_j| − d_ij)/d_ij)², total E = Σ_links e_ij
    (eq. 24), stiffness k_ij = 8λ_E/(3 d_ij) (dA_i + dA_j)/2 (eq. 28), d_ij the reference edge length,
    dA the nodal areas of eq. (27).  Each link is split among the cells that contain it (one on the
    boundary, two inside), so on cell T with edges m the energy density is the constant

        W_T = Σ_m k_m (|A E_m| − d_m)² / (2 d_m n_m |T|),   E_m = reference edge vector,

    (A E_m is the current edge vector), held in a DG0 coefficient, and ∫ W_T dx = Σ_links e_ij.  The
    forces −∂E/∂X are then eq. (26) summed over links (eq. 25), assembled in parallel like any energy.
    The model represents only λ_E = μ_E (Appendix A).
    """

    def __init__(self, network, lambda_E, mu_E=None):
        mu_E = lambda_E if mu_E is None else mu_E
        check(lambda_E > 0, "lambda_E", "spring model modulus must be > 0", lambda_E)
        if abs(mu_E - lambda_E) > 1e-12 * abs(lambda_E):
            raise ParameterError(
                "mu_E", f"the spring model represents only mu_E = lambda_E = {lambda_E} (a lattice of "
                "central springs has a fixed Poisson ratio, paper App. A); use an energy model "
                "(neo-hookean or linear) for mu_E != lambda_E", mu_E)
        check(network.dim == 2, "dim", "the spring model is implemented for 2-D triangle meshes", network.dim)
        self.lambda_E = float(lambda_E)
        msh = network.mesh
        links = self.cell_links(network)
        W = fem.Function(compat.function_space(msh, "DG", 0, 12))
        dg_dofs = compat.cell_dofs(W.function_space)[:, 0]
        data = W.x.array.reshape(-1, 12)
        data[dg_dofs, :6] = links["E"].reshape(-1, 6)
        data[dg_dofs, 6:9] = links["k"] / (2 * links["d"] * links["n"] * links["area"][:, None])
        data[dg_dofs, 9:12] = links["d"]
        A = ufl.Identity(2) + ufl.grad(network.q)
        density = 0
        for m in range(3):
            AE = A * ufl.as_vector([W[2 * m], W[2 * m + 1]])
            density += W[6 + m] * (ufl.sqrt(ufl.dot(AE, AE)) - W[9 + m]) ** 2
        self.coefficients = W
        super().__init__(network, density * ufl.dx(domain=msh, metadata={"quadrature_degree": 1}))
        # The same forces by eq. (26) over the owned cells' edges, compiled: 5-10x faster than the
        # assembly of the energy's derivative, which stays the definition (and is what the tests
        # compare this with, to rounding).
        nc = len(network.cells)
        ends, first, share = owned_links(network, links)
        self._ends = np.ascontiguousarray(ends[first], dtype=np.int64)
        self._d = np.ascontiguousarray(links["d"][:nc].ravel()[first])
        self._kn = np.ascontiguousarray(links["k"][:nc].ravel()[first] * share)
        self._x_local = network.s_local
        self._q_local = network.q_local
        self._F_local = self._array.reshape(-1, network.dim)

    def compute(self):
        """Nodal forces on the owned nodes, (n_owned, 2): eq. (26) summed over links (eq. 25)."""
        _spring_forces(self._x_local, self._q_local, self._ends, self._d, self._kn, self._F_local)
        if self._parallel:
            compat.scatter_reverse_add(self._work.x)
        return self._owned

    def fingerprint(self):
        return {"model": "spring", "lambda_E": self.lambda_E}

    def compute_from_energy(self):
        """The same forces assembled from −∂E/∂X of the UFL link energy (the definition)."""
        return super().compute()

    def cell_links(self, network):
        """Per local cell and edge m: node pair, reference edge vector, d, n, area, and the stiffness k (eq. 28)."""
        links = network_links(network)
        ends, d, dA = links["ends"], links["d"], network.dA_local
        links["k"] = 8 * self.lambda_E / (3 * d) * (dA[ends[:, :, 0]] + dA[ends[:, :, 1]]) / 2
        return links


def network_links(network):
    """The links (mesh edges) of a 2-D network, per local cell and edge m (opposite vertex m).

    ``ends`` (nc, 3, 2) local node pairs, ``E`` reference edge vectors, ``d`` reference lengths,
    ``n`` how many cells of the whole mesh share the edge (1 on the boundary, 2 inside; counted on
    input node numbers gathered from all ranks, so partition boundaries count right) and ``area``
    the cells' reference areas.  A quantity summed over the owned cells' edges with weight 1/n
    counts every link of the mesh once (collective).
    """
    cells = compat.cell_dofs(network.V)
    s = network.s_local
    ends = np.stack([cells[:, [1, 2]], cells[:, [2, 0]], cells[:, [0, 1]]], axis=1)  # (nc, 3, 2)
    E = s[ends[:, :, 1]] - s[ends[:, :, 0]]
    d = np.linalg.norm(E, axis=2)
    gid = network.global_ids_local[ends]
    keys = np.minimum(gid[..., 0], gid[..., 1]) * network.n_global + np.maximum(gid[..., 0], gid[..., 1])
    owned = keys[: len(network.cells)].ravel()
    every, counts = np.unique(np.concatenate(network.comm.allgather(owned)), return_counts=True)
    n = counts[np.searchsorted(every, keys)].astype(float)
    area = np.abs(meshes.signed_volumes(s, cells)) / 2
    return {"ends": ends, "E": E, "d": d, "n": n, "area": area}


def owned_links(network, links):
    """Each edge of this rank's owned cells once: (cell-edge node pairs, index of each edge's first
    entry, its share = owned cells here holding it / cells of the mesh holding it).  The shares of
    an edge sum to one over the ranks, so a sum over these links counts every mesh link once."""
    nc = len(network.cells)
    ends = links["ends"][:nc].reshape(-1, 2)
    gid = network.global_ids_local[ends]
    keys = np.minimum(gid[:, 0], gid[:, 1]) * network.n_global + np.maximum(gid[:, 0], gid[:, 1])
    _, first, here = np.unique(keys, return_index=True, return_counts=True)
    return ends, first, here / links["n"][:nc].ravel()[first]


@numba.njit(cache=True)
def _spring_forces(s, q, ends, d, kn, F):
    """F = Σ_links −k/n (|v| − d)/d v/|v| on each end (eq. 26), v = X_i − X_j; F zeroed first."""
    F[:] = 0.0
    for e in range(ends.shape[0]):
        i = ends[e, 0]
        j = ends[e, 1]
        vx = s[i, 0] + q[i, 0] - s[j, 0] - q[j, 0]
        vy = s[i, 1] + q[i, 1] - s[j, 1] - q[j, 1]
        length = np.sqrt(vx * vx + vy * vy)
        c = -kn[e] * (length - d[e]) / (d[e] * length)
        F[i, 0] += c * vx
        F[i, 1] += c * vy
        F[j, 0] -= c * vx
        F[j, 1] -= c * vy

