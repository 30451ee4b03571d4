"""Spreading S and interpolation S* between Lagrangian points and a periodic grid.

Discrete forms of eqs. (10)-(11) of Strychalski, Copos, Lewis & Guy,
J. Comput. Phys. 282 (2015), on the periodic grid x_i = i h, h = L / N
(:class:`fem_poroib.fluid.PeriodicGrid`), with delta_h(x) = prod_d phi(x_d/h)/h
(:mod:`fem_poroib.kernels`):

    f(x_i) = sum_k  F~_k delta_h(x_i - X_k),                          (10)
    U_k    = sum_i  u(x_i) delta_h(x_i - X_k) h^d.                    (11)

F~_k is the NODAL force of Lagrangian point k (its force density times its
area/volume weight, i.e. the quadrature of the integral over Gamma in eq. 10);
the caller passes F~ directly.  For kernels with sum_j phi(r - j) = 1 this
gives exact force conservation, sum_i f(x_i) h^d = sum_k F~_k, and the two
operators are adjoint to rounding,

    sum_i f(x_i) . u(x_i) h^d = sum_k F~_k . U_k.

Distances are periodic: X may lie outside [0, L)^d and every stencil index is
wrapped modulo N.  :meth:`Transfer.set_points` computes, once per set of
positions, the stencil base indices and the 1-D kernel weights (compiled), and
:meth:`Transfer.spread` / :meth:`Transfer.interpolate` reuse them.

:func:`stencil_weights` gives all ``width`` weights of one point at once: with
the fractional offset r0 = s - floor(s) (s the position in grid units) the four
peskin4 weights share one square root q = sqrt(1 + 4 r0 - 4 r0^2),

    (3 - 2 r0 - q)/8, (3 - 2 r0 + q)/8, (1 + 2 r0 + q)/8, (1 + 2 r0 - q)/8,

the three peskin3 weights, with r = s - round(s) and q = sqrt(1 - 3 r^2),
(2 - 3r - q)/6, (1 + q)/3, (2 + 3r - q)/6, and the cosine weights one sine and
one cosine of pi r0 / 2.  (It lives here, in the file of its compiled callers, because numba's on-disk
cache does not notice changes to a jitted function in another module.)

Parallel use: the grid is replicated on every rank; each rank sets only the
points it owns, and :meth:`Transfer.spread` sums the ranks' grids with an
in-place ``Allreduce(SUM)`` when ``comm.size > 1``.  Interpolation is local.
"""

import math

import numba
import numpy as np

from .errors import ParameterError, check
from .fluid import PeriodicGrid
from .kernels import get_kernel

__all__ = ["Transfer", "stencil_weights"]


@numba.njit(cache=True, fastmath=False)
def stencil_weights(kid, s, w):
    """Stencil of a point at s (grid units): fill w[0:width] with phi(s - (base + j)), return base.

    base = floor(s) - 1 for the 4-point kernels, round(s) - 1 (= floor(s - 1/2)) for peskin3; the
    weights equal ``DeltaKernel.phi`` (fem_poroib.kernels) at the distances s - base - j to rounding, and use one square
    root (peskin4, peskin3) or one sine/cosine pair (cosine) per point and axis.
    """
    if kid == 1:
        fb = math.floor(s - 0.5)
        r = s - fb - 1.0                               # in [-1/2, 1/2)
        q = math.sqrt(max(1.0 - 3.0 * r * r, 0.0))
        w[0] = (2.0 - 3.0 * r - q) / 6.0
        w[1] = (1.0 + q) / 3.0
        w[2] = (2.0 + 3.0 * r - q) / 6.0
        return int(fb)
    fb = math.floor(s)
    r0 = s - fb                                        # in [0, 1)
    if kid == 0:
        q = math.sqrt(max(1.0 + 4.0 * r0 - 4.0 * r0 * r0, 0.0))
        w[0] = (3.0 - 2.0 * r0 - q) * 0.125
        w[1] = (3.0 - 2.0 * r0 + q) * 0.125
        w[2] = (1.0 + 2.0 * r0 + q) * 0.125
        w[3] = (1.0 + 2.0 * r0 - q) * 0.125
    else:
        c = math.cos(0.5 * math.pi * r0)
        sn = math.sin(0.5 * math.pi * r0)
        w[0] = (1.0 - sn) * 0.25
        w[1] = (1.0 + c) * 0.25
        w[2] = (1.0 + sn) * 0.25
        w[3] = (1.0 - c) * 0.25
    return int(fb) - 1


@numba.njit(cache=True, fastmath=False)
def _stencil(X, inv_h, N, width, kid, idx, wts):
    """idx[k, a, j] = wrapped grid index base + j, wts[k, a, j] = phi(s - (base + j)), s = X[k, a] / h."""
    M = X.shape[0]
    d = X.shape[1]
    fN = float(N)
    inv_N = 1.0 / fN
    for k in range(M):
        for a in range(d):
            s = X[k, a] * inv_h
            s = s - fN * np.floor(s * inv_N)         # wrap into [0, N]
            b = stencil_weights(kid, s, wts[k, a])
            bm = b % N
            for j in range(width):
                ii = bm + j
                if ii >= N:
                    ii -= N
                idx[k, a, j] = ii


@numba.njit(cache=True, fastmath=False)
def _spread2(F, idx, wts, scale, f):
    N0 = f.shape[1]
    N1 = f.shape[2]
    for c in range(2):
        for i in range(N0):
            for j in range(N1):
                f[c, i, j] = 0.0
    M = F.shape[0]
    w = idx.shape[2]
    for k in range(M):
        F0 = F[k, 0] * scale
        F1 = F[k, 1] * scale
        for a in range(w):
            ia = idx[k, 0, a]
            wa = wts[k, 0, a]
            g0 = F0 * wa
            g1 = F1 * wa
            for b in range(w):
                jb = idx[k, 1, b]
                wb = wts[k, 1, b]
                f[0, ia, jb] += g0 * wb
                f[1, ia, jb] += g1 * wb


@numba.njit(cache=True, fastmath=False)
def _spread3(F, idx, wts, scale, f):
    N0 = f.shape[1]
    N1 = f.shape[2]
    N2 = f.shape[3]
    for c in range(3):
        for i in range(N0):
            for j in range(N1):
                for l in range(N2):
                    f[c, i, j, l] = 0.0
    M = F.shape[0]
    w = idx.shape[2]
    for k in range(M):
        F0 = F[k, 0] * scale
        F1 = F[k, 1] * scale
        F2 = F[k, 2] * scale
        for a in range(w):
            ia = idx[k, 0, a]
            wa = wts[k, 0, a]
            for b in range(w):
                jb = idx[k, 1, b]
                wab = wa * wts[k, 1, b]
                g0 = F0 * wab
                g1 = F1 * wab
                g2 = F2 * wab
                for c in range(w):
                    lc = idx[k, 2, c]
                    wc = wts[k, 2, c]
                    f[0, ia, jb, lc] += g0 * wc
                    f[1, ia, jb, lc] += g1 * wc
                    f[2, ia, jb, lc] += g2 * wc


@numba.njit(cache=True, fastmath=False)
def _interp2(u, idx, wts, U):
    M = U.shape[0]
    w = idx.shape[2]
    for k in range(M):
        s0 = 0.0
        s1 = 0.0
        for a in range(w):
            ia = idx[k, 0, a]
            wa = wts[k, 0, a]
            t0 = 0.0
            t1 = 0.0
            for b in range(w):
                jb = idx[k, 1, b]
                wb = wts[k, 1, b]
                t0 += u[0, ia, jb] * wb
                t1 += u[1, ia, jb] * wb
            s0 += t0 * wa
            s1 += t1 * wa
        U[k, 0] = s0
        U[k, 1] = s1


@numba.njit(cache=True, fastmath=False)
def _interp3(u, idx, wts, U):
    M = U.shape[0]
    w = idx.shape[2]
    for k in range(M):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for a in range(w):
            ia = idx[k, 0, a]
            wa = wts[k, 0, a]
            for b in range(w):
                jb = idx[k, 1, b]
                wab = wa * wts[k, 1, b]
                t0 = 0.0
                t1 = 0.0
                t2 = 0.0
                for c in range(w):
                    lc = idx[k, 2, c]
                    wc = wts[k, 2, c]
                    t0 += u[0, ia, jb, lc] * wc
                    t1 += u[1, ia, jb, lc] * wc
                    t2 += u[2, ia, jb, lc] * wc
                s0 += t0 * wab
                s1 += t1 * wab
                s2 += t2 * wab
        U[k, 0] = s0
        U[k, 1] = s1
        U[k, 2] = s2


def _comm_size(comm):
    if comm is None:
        return 1
    if hasattr(comm, "Get_size"):
        return int(comm.Get_size())
    return int(comm.size)


class Transfer:
    """Spreading (eq. 10) and interpolation (eq. 11) on a :class:`PeriodicGrid`.

    ``kernel`` is a name from :data:`fem_poroib.kernels.KERNELS` (default
    ``"peskin4"``); ``comm`` an optional mpi4py communicator over which
    :meth:`spread` sums the replicated grid.
    """

    def __init__(self, grid, kernel="peskin4", comm=None):
        if not isinstance(grid, PeriodicGrid):
            raise ParameterError("grid", "must be a PeriodicGrid", type(grid).__name__)
        self.grid = grid
        self.kernel = get_kernel(kernel)
        self.comm = comm
        self._comm_size = _comm_size(comm)
        d, w = grid.dim, self.kernel.width
        self._dim = d
        self._idx_buf = np.zeros((0, d, w), dtype=np.int64)
        self._wts_buf = np.zeros((0, d, w), dtype=np.float64)
        self._M = 0
        self._spread_k = _spread2 if d == 2 else _spread3
        self._interp_k = _interp2 if d == 2 else _interp3
        self._scale = 1.0 / grid.h ** d

    @property
    def num_points(self):
        """Number of Lagrangian points of the current :meth:`set_points` call."""
        return self._M

    def set_points(self, X):
        """Set the Lagrangian positions X (M, d) and compute their stencils (indices and weights)."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        d = self._dim
        if X.ndim != 2 or X.shape[1] != d:
            raise ParameterError("X", f"must be an array of shape (M, {d})", X.shape)
        M = X.shape[0]
        if M > self._idx_buf.shape[0]:
            w = self.kernel.width
            cap = max(M, int(1.25 * self._idx_buf.shape[0]))
            self._idx_buf = np.empty((cap, d, w), dtype=np.int64)
            self._wts_buf = np.empty((cap, d, w), dtype=np.float64)
        self._M = M
        self._idx = self._idx_buf[:M]
        self._wts = self._wts_buf[:M]
        if M:
            amax = float(np.abs(X).max())            # NaN/inf fail the comparison below
            check(amax <= 1e12 * self.grid.L, "X",
                  "positions must be finite and within 1e12 box lengths of the origin", amax)
            _stencil(X, 1.0 / self.grid.h, self.grid.N, self.kernel.width, self.kernel.kid,
                     self._idx, self._wts)

    def _need_points(self):
        if not hasattr(self, "_idx"):
            raise ParameterError("X", "set_points must be called before spread/interpolate", None)

    def spread(self, F, out=None):
        """Grid force density f (d, N, .., N) from the nodal forces F (M, d) at the current points."""
        self._need_points()
        g = self.grid
        F = np.ascontiguousarray(F, dtype=np.float64)
        if F.shape != (self._M, self._dim):
            raise ParameterError("F", f"must have shape ({self._M}, {self._dim})", F.shape)
        if out is None:
            out = np.empty(g.vector_shape, dtype=np.float64)
        elif (out.shape != g.vector_shape or out.dtype != np.float64
              or not out.flags.c_contiguous):
            raise ParameterError("out", f"must be a C-contiguous float64 array of shape {g.vector_shape}",
                                 out.shape)
        self._spread_k(F, self._idx, self._wts, self._scale, out)
        if self._comm_size > 1:
            from mpi4py import MPI
            self.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out

    def interpolate(self, u, out=None):
        """Values U (M, d) at the current points of the grid field u (d, N, .., N)."""
        self._need_points()
        g = self.grid
        u = np.ascontiguousarray(u, dtype=np.float64)
        if u.shape != g.vector_shape:
            raise ParameterError("u", f"must have shape {g.vector_shape}", u.shape)
        if out is None:
            out = np.empty((self._M, self._dim), dtype=np.float64)
        elif out.shape != (self._M, self._dim) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ParameterError("out", f"must be a C-contiguous float64 array of shape ({self._M}, {self._dim})",
                                 out.shape)
        self._interp_k(u, self._idx, self._wts, out)
        return out
