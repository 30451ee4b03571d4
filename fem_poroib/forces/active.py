"""Active contraction of the network's links: the travelling wave of the crawling cell (eq. 68)."""

import math

import numba
import numpy as np
from dolfinx import fem
from mpi4py import MPI

from .. import compat
from ..errors import check, is_real
from .springs import network_links, owned_links

__all__ = ["ActiveContraction"]


class ActiveContraction:
    """Active contraction of the network's links (paper eq. 68): a travelling wave of tension.

    Every link ij of the mesh (an edge) pulls its two ends together with the tension

        f_ij(t) = (A/2) (cos(κ x̄_ij − ω t) |v̂_ij · ŷ| + 1)   (0 <= f_ij <= A),

    x̄_ij the reference longitudinal coordinate of the link's midpoint, v̂_ij the link's current
    unit vector, ŷ the lateral direction, κ = 2π/wavelength, ω = 2π/period.  The nodal forces
    are F̃_i += f_ij v̂_ij and F̃_j −= f_ij v̂_ij (v̂_ij from i to j): equal and opposite on
    the two ends, so the active forces sum to zero and only the substrate can move the cell.  They
    are −∂/∂X Σ f_ij ℓ_ij with the tensions held fixed (the work of a prescribed tension; the
    force is active, it has no energy).  A is a force (pN) per link, as Table 2's unit says.

    The paper writes (v̂_ij · ŷ), whose sign depends on which end of the link is called i; we
    take its magnitude, so that a link's tension does not depend on how its ends are numbered
    and lateral links (|v̂·ŷ| = 1) carry the full wave.
    """

    def __init__(self, network, A, wavelength, period, clock, axis=0):
        check(network.dim == 2, "active", "active contraction is implemented for 2-D networks", network.dim)
        for key, value in (("A", A), ("wavelength", wavelength), ("period", period)):
            check(is_real(value) and value > 0, f"active.{key}", "must be finite and > 0", value)
        self.network = network
        self.acts_on = network
        self.A = float(A)
        self.kappa = 2 * math.pi / float(wavelength)
        self.omega = 2 * math.pi / float(period)
        self.clock = clock
        links = network_links(network)
        ends, first, share = owned_links(network, links)
        self._ends = np.ascontiguousarray(ends[first], dtype=np.int64)
        self._w = np.ascontiguousarray(share)
        s = network.s_local
        self._xmid = np.ascontiguousarray(0.5 * (s[self._ends[:, 0], axis] + s[self._ends[:, 1], axis]))
        self._cos, self._sin = np.cos(self.kappa * self._xmid), np.sin(self.kappa * self._xmid)
        self._lateral = 1 - axis
        self._work = fem.Function(network.V)
        self._F_local = self._work.x.array.reshape(-1, 2)
        self._owned = self._F_local[: network.n_owned]
        self._parallel = network.comm.size > 1

    def fingerprint(self):
        return {"A": self.A, "kappa": self.kappa, "omega": self.omega}

    def tensions(self, t=None):
        """f_ij of the links of this rank's owned cells (each once)."""
        t = self.clock.t if t is None else t
        X = self.network.s_local + self.network.q_local
        v = X[self._ends[:, 1]] - X[self._ends[:, 0]]
        lateral = np.abs(v[:, self._lateral]) / np.linalg.norm(v, axis=1)
        return 0.5 * self.A * (np.cos(self.kappa * self._xmid - self.omega * t) * lateral + 1.0)

    def compute(self):
        """Nodal forces on the owned nodes, (n_owned, 2), at the clock's time."""
        phase = self.omega * self.clock.t
        _active_forces(self.network.s_local, self.network.q_local, self._ends, self._w, self._cos, self._sin,
                       0.5 * self.A, math.cos(phase), math.sin(phase), self._lateral, self._F_local)
        if self._parallel:
            compat.scatter_reverse_add(self._work.x)
        return self._owned

    def work(self, tensions):
        """Σ f_ij ℓ_ij for given (frozen) tensions: its −gradient is :meth:`compute` (collective)."""
        X = self.network.s_local + self.network.q_local
        lengths = np.linalg.norm(X[self._ends[:, 1]] - X[self._ends[:, 0]], axis=1)
        return self.network.comm.allreduce(float(np.sum(self._w * tensions * lengths)), op=MPI.SUM)


@numba.njit(cache=True)
def _active_forces(s, q, ends, w, cos_kx, sin_kx, half_A, cos_wt, sin_wt, lateral, F):
    """F_i += f v̂, F_j −= f v̂ over the links, f = w (A/2)(cos(κ x̄ − ωt)|v̂_lateral| + 1); F zeroed first.

    cos(κ x̄ − ωt) = cos κx̄ cos ωt + sin κx̄ sin ωt, with cos κx̄ and sin κx̄ computed once.  The loop
    over links has the shape of the springs' (forces.springs._spring_forces): another force law per
    link, kept as its own compiled loop so that each stays one pass without a callback."""
    F[:] = 0.0
    for e in range(ends.shape[0]):
        i = ends[e, 0]
        j = ends[e, 1]
        vx = s[j, 0] + q[j, 0] - s[i, 0] - q[i, 0]
        vy = s[j, 1] + q[j, 1] - s[i, 1] - q[i, 1]
        length = np.sqrt(vx * vx + vy * vy)
        ux = vx / length
        uy = vy / length
        wave = cos_kx[e] * cos_wt + sin_kx[e] * sin_wt
        f = w[e] * half_A * (wave * abs(uy if lateral == 1 else ux) + 1.0)
        F[i, 0] += f * ux
        F[i, 1] += f * uy
        F[j, 0] -= f * ux
        F[j, 1] -= f * uy

