"""Hookean links of zero rest length between two structures (eqs. 53, 60), in 2-D or 3-D."""

import numba
import numpy as np
from mpi4py import MPI

from ..errors import ParameterError, check, is_real
from ..structures import Curve, Network

__all__ = ["Links"]


@numba.njit(cache=True)
def _gather_ends(X, local, mine, P):
    """P[j] = X[local[j]] for the links whose end this rank holds (``mine``), 0 for the others."""
    for j in range(local.shape[0]):
        for c in range(P.shape[1]):
            P[j, c] = X[local[j], c] if mine[j] else 0.0


@numba.njit(cache=True)
def _link_forces(Pa, Pb, kw, la, ma, lb, mb, Fa, Fb):
    """Link by link in order, f = kw (X_b − X_a): Fa[la] += f where this rank holds a's end (ma),
    Fb[lb] −= f where it holds b's (mb); Fa, Fb zeroed first."""
    Fa[:] = 0.0
    Fb[:] = 0.0
    for j in range(kw.shape[0]):
        for c in range(Pa.shape[1]):
            f = kw[j] * (Pb[j, c] - Pa[j, c])
            if ma[j]:
                Fa[la[j], c] += f
            if mb[j]:
                Fb[lb[j], c] -= f


class Links:
    """Hookean links of zero rest length between points of two structures (eq. 53), balanced by eq. 60.

    Link j joins point ``ia[j]`` of structure ``a`` to point ``ib[j]`` of ``b``.  ``k`` is the
    stiffness of the force density on side a, F_a = k (X_b − X_a); the nodal force on a is
    F̃_a = k w_a (X_b − X_a) (w_a the point's quadrature weight: a curve's ds, a network's dA, a
    surface's dA) and the one on b is −F̃_a, so the two spread forces cancel exactly (eq. 60) whatever
    the two sides' weights: the density on b is k (w_a/w_b) (X_a − X_b).  ``weights`` (one per link, in
    [0, 1]; default 1) scales link j's k: a link partly cut keeps that share of its stiffness.

    A side is a :class:`~fem_poroib.structures.Curve` (indices are curve points, held on every rank)
    or a distributed structure, a :class:`~fem_poroib.structures.Network` or
    :class:`~fem_poroib.structures.Surface` (indices are input-mesh node numbers, each owned by one
    rank).  Every rank evaluates every link, in order, from the link ends' positions (a distributed
    side's are summed over the ranks that own them: one reduction of n_links × d numbers per side
    and call), and adds each link's force where it holds that end; so every rank holds the same curve
    forces, and the links' arithmetic does not depend on the partition (their weights, a distributed
    side's lumped areas, are sums over cells in the partition's order: equal to rounding) (collective).
    """

    def __init__(self, a, ia, b, ib, k, weights=None):
        check(is_real(k) and k >= 0, "k", "link stiffness must be finite and >= 0", k)
        ia, ib = np.asarray(ia, dtype=np.int64), np.asarray(ib, dtype=np.int64)
        if ia.shape != ib.shape or ia.ndim != 1:
            raise ParameterError("links", "the two index lists must have the same length", (ia.shape, ib.shape))
        w = np.ones(ia.size) if weights is None else np.asarray(weights, dtype=float)
        check(w.shape == ia.shape and bool(np.all((w >= 0) & (w <= 1))), "weights",
              "must be one factor in [0, 1] of k per link", w.shape)
        check(a.dim == b.dim, "links", f"must join structures of one dimension (a is {a.dim}-D, b is {b.dim}-D)",
              (a.dim, b.dim))
        self.a, self.b, self.k = a, b, float(k)
        self.dim = a.dim
        self.acts_on = None  # a term between two structures: compute() returns {structure: forces}
        self.comm = next((s.comm for s in (a, b) if isinstance(s, Network)), None)
        self._parallel = self.comm is not None and self.comm.size > 1
        self._local, self._mine = {}, {}
        for side, idx, struct in (("a", ia, a), ("b", ib, b)):
            if isinstance(struct, Network):  # input node numbers -> this rank's owned nodes
                local = np.zeros(idx.size, dtype=np.int64)
                mine = np.zeros(idx.size, dtype=bool)
                if struct.n_owned:
                    order = np.argsort(struct.global_ids)
                    pos = np.minimum(np.searchsorted(struct.global_ids, idx, sorter=order), struct.n_owned - 1)
                    local = order[pos]
                    mine = struct.global_ids[local] == idx
                found = struct.comm.allreduce(int(mine.sum()))
                check(found == idx.size, "links", f"{type(struct).__name__.lower()} node numbers must be in "
                      f"0..{struct.n_global - 1}")
            elif isinstance(struct, Curve):
                check(bool(np.all((idx >= 0) & (idx < struct.n))), "links", f"curve point indices in 0..{struct.n - 1}")
                local, mine = idx, np.ones(idx.size, dtype=bool)
            else:
                raise ParameterError("links", "sides must be curves, networks or surfaces", type(struct).__name__)
            self._local[side] = np.ascontiguousarray(np.where(mine, local, 0))
            self._mine[side] = mine
        self.n_links = ia.size
        wa = a.ds if isinstance(a, Curve) else a.dA
        self.weights = w  # link j's stiffness is k weights[j] (a link partly cut: scene's links.cut_edge)
        self._kw = np.ascontiguousarray(self.k * w * self._ends("a", wa[:, None])[:, 0])
        self._P = {side: np.zeros((self.n_links, self.dim)) for side in ("a", "b")}
        self._out = None

    def _ends(self, side, values, out=None):
        """The (n_links, m) values at side's link ends, on every rank (collective for a distributed side)."""
        if out is None:
            out = np.zeros((self.n_links, values.shape[1]))
        _gather_ends(values, self._local[side], self._mine[side], out)
        struct = self.a if side == "a" else self.b
        if self._parallel and isinstance(struct, Network):
            self.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)  # each end is owned by exactly one rank
        return out

    def _positions(self):
        if self._out is None:
            d = self.dim
            self._X = {s: np.empty((st.n_owned, d)) for s, st in (("a", self.a), ("b", self.b))}
            self._out = {self.a: np.empty((self.a.n_owned, d)), self.b: np.empty((self.b.n_owned, d))}
        return [self._ends(side, struct.positions_into(self._X[side]), self._P[side])
                for side, struct in (("a", self.a), ("b", self.b))]

    def compute(self):
        """Nodal forces {structure: array}: (M, d) for a curve (every rank), (n_owned, d) otherwise."""
        Pa, Pb = self._positions()
        _link_forces(Pa, Pb, self._kw, self._local["a"], self._mine["a"], self._local["b"], self._mine["b"],
                     self._out[self.a], self._out[self.b])
        return self._out

    def lengths(self):
        """|X_b − X_a| of every link, in order, on every rank (collective)."""
        Pa, Pb = self._positions()
        return np.linalg.norm(Pb - Pa, axis=1)

    def fingerprint(self):
        out = {"k": self.k, "links": self.n_links, "a": self.a.name, "b": self.b.name}
        if np.any(self.weights != 1):
            out["weights_sum"] = float(self.weights.sum())
        return out

    def energy(self):
        """Σ_links (k w_a / 2) |X_a − X_b|² (collective with a distributed side)."""
        Pa, Pb = self._positions()
        return 0.5 * float(np.sum(self._kw * np.sum((Pb - Pa) ** 2, axis=1)))
