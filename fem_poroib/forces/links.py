"""Hookean links of zero rest length between two structures (eqs. 53, 60)."""

import numba
import numpy as np
from mpi4py import MPI

from ..errors import ParameterError, check, is_real
from ..structures import Curve, Network

__all__ = ["Links"]


@numba.njit(cache=True)
def _link_forces(Xa, Xb, ia, ib, kw, Fa, Fb):
    """Fa[ia] += kw (Xb[ib] − Xa[ia]), Fb[ib] −= the same, link by link in order; Fa, Fb zeroed first."""
    Fa[:] = 0.0
    Fb[:] = 0.0
    for j in range(ia.shape[0]):
        i, m = ia[j], ib[j]
        fx = kw[j] * (Xb[m, 0] - Xa[i, 0])
        fy = kw[j] * (Xb[m, 1] - Xa[i, 1])
        Fa[i, 0] += fx
        Fa[i, 1] += fy
        Fb[m, 0] -= fx
        Fb[m, 1] -= fy


class Links:
    """Hookean links of zero rest length between points of two structures (eq. 53), balanced by eq. 60.

    Link j joins point ``ia[j]`` of structure ``a`` to point ``ib[j]`` of ``b``.  ``k`` is the
    stiffness of the force density on side a, F_a = k (X_b − X_a); the nodal force on a is
    F̃_a = k w_a (X_b − X_a) (w_a the point's quadrature weight) and the one on b is −F̃_a, so the
    two spread forces cancel exactly (eq. 60) whatever the two sides' weights: the density on b is
    k (w_a/w_b) (X_a − X_b).

    A side is a :class:`~fem_poroib.structures.Curve` (indices are curve points, held on every
    rank) or a :class:`~fem_poroib.structures.Network` (indices are input-mesh node numbers).  With
    a network side each rank handles the links whose network node it owns, and the curve side's
    forces are summed over the ranks, so every rank holds the same curve forces (collective).
    """

    def __init__(self, a, ia, b, ib, k):
        check(is_real(k) and k >= 0, "k", "link stiffness must be finite and >= 0", k)
        ia, ib = np.asarray(ia, dtype=np.int64), np.asarray(ib, dtype=np.int64)
        if ia.shape != ib.shape or ia.ndim != 1:
            raise ParameterError("links", "the two index lists must have the same length", (ia.shape, ib.shape))
        if isinstance(a, Network) and isinstance(b, Network):
            raise ParameterError("links", "links between two networks are not supported", None)
        self.a, self.b, self.k = a, b, float(k)
        self.acts_on = None  # a term between two structures: compute() returns {structure: forces}
        self.network = a if isinstance(a, Network) else b if isinstance(b, Network) else None
        keep = np.ones(ia.size, dtype=bool)
        self._local = {}
        for side, idx in (("a", ia), ("b", ib)):
            struct = a if side == "a" else b
            if isinstance(struct, Network):  # input node numbers -> this rank's owned nodes
                local = np.zeros(idx.size, dtype=np.int64)
                mine = np.zeros(idx.size, dtype=bool)
                if struct.n_owned:
                    order = np.argsort(struct.global_ids)
                    pos = np.minimum(np.searchsorted(struct.global_ids, idx, sorter=order), struct.n_owned - 1)
                    local = order[pos]
                    mine = struct.global_ids[local] == idx
                found = struct.comm.allreduce(int(mine.sum()))
                check(found == idx.size, "links", f"network node numbers must be in 0..{struct.n_global - 1}")
                keep &= mine
                self._local[side] = local
            elif isinstance(struct, Curve):
                check(bool(np.all((idx >= 0) & (idx < struct.n))), "links", f"curve point indices in 0..{struct.n - 1}")
                self._local[side] = idx
            else:
                raise ParameterError("links", "sides must be curves or networks", type(struct).__name__)
        self.n_links = ia.size
        self._keep = keep
        self.ia, self.ib = self._local["a"][keep], self._local["b"][keep]
        wa = a.ds if isinstance(a, Curve) else a.dA
        self._kw = np.ascontiguousarray(self.k * wa[self.ia])
        self.ia, self.ib = np.ascontiguousarray(self.ia), np.ascontiguousarray(self.ib)
        self._out = None

    def compute(self):
        """Nodal forces {structure: array}: (M, 2) for a curve (every rank), (n_owned, d) for a network."""
        if self._out is None:
            self._Xa = np.empty((self.a.n_owned, 2))
            self._Xb = np.empty((self.b.n_owned, 2))
            self._out = {self.a: np.empty((self.a.n_owned, 2)), self.b: np.empty((self.b.n_owned, 2))}
        Fa, Fb = self._out[self.a], self._out[self.b]
        _link_forces(self.a.positions_into(self._Xa), self.b.positions_into(self._Xb), self.ia, self.ib, self._kw,
                     Fa, Fb)
        if self.network is not None and self.network.comm.size > 1:
            for struct, F in ((self.a, Fa), (self.b, Fb)):
                if struct is not self.network:
                    self.network.comm.Allreduce(MPI.IN_PLACE, F, op=MPI.SUM)  # curve forces from every rank's links
        return self._out

    def fingerprint(self):
        return {"k": self.k, "links": self.n_links, "a": self.a.name, "b": self.b.name}

    def energy(self):
        """Σ_links (k w_a / 2) |X_a − X_b|² (collective with a network side)."""
        Xa = self.a.positions_into(np.empty((self.a.n_owned, 2)))
        Xb = self.b.positions_into(np.empty((self.b.n_owned, 2)))
        e = 0.5 * float(np.sum(self._kw * np.sum((Xb[self.ib] - Xa[self.ia]) ** 2, axis=1)))
        return self.network.comm.allreduce(e, op=MPI.SUM) if self.network is not None else e
