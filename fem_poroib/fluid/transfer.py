"""Spreading S and interpolation S* between Lagrangian points and a periodic grid.

Discrete forms of eqs. (10)-(11) of Strychalski, Copos, Lewis & Guy,
J. Comput. Phys. 282 (2015), on the periodic grid x_i = i h, h = L / N
(:class:`fem_poroib.fluid.PeriodicGrid`), with delta_h(x) = prod_d phi(x_d/h)/h
(:mod:`fem_poroib.fluid.kernels`):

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
positions, the stencil (compiled): one wrapped base index per point and axis
(int32) and the ``width`` 1-D kernel weights per point and axis, and
:meth:`Transfer.spread` / :meth:`Transfer.interpolate` reuse them in either
order.  Along the last (contiguous) grid axis a stencil is wrapped only when it
crosses the periodic seam (checked once per point); otherwise its rows are
contiguous and the compiled loops use unsigned indices, which numba does not
wrap-around check, so that LLVM vectorises them.  The stencil computation
itself runs as branch-free loops that LLVM vectorises (one square root per
point and axis for the Peskin kernels).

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

from ..errors import ParameterError, check
from .stokes import PeriodicGrid, empty_grid
from .kernels import get_kernel

__all__ = ["Transfer", "stencil_weights"]


@numba.njit(cache=True, fastmath=False)
def stencil_weights(kid, s, w):
    """Stencil of a point at s (grid units): fill w[0:width] with phi(s - (base + j)), return base.

    base = floor(s) - 1 for the 4-point kernels, round(s) - 1 (= floor(s - 1/2)) for peskin3; the
    weights equal ``DeltaKernel.phi`` (fem_poroib.fluid.kernels) at the distances s - base - j to rounding, and use one square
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


# --- compiled kernels -----------------------------------------------------------------------------
# The stencil of a point is stored as ONE wrapped base index per axis (int32, in [0, N)) and the
# ``width`` weights per axis; its nodes along an axis are base, base+1, .., base+width-1, wrapped
# modulo N only where base + width > N.  The sizes are read per axis from the grid array, so the
# same loops spread into one rank's x-slab padded with ghost planes (fem_poroib.fluid.distributed), whose
# base indices along x are local and never wrap.  That is checked once per point for the last (contiguous)
# axis, whose innermost loop then runs over contiguous memory with unsigned indices (numba adds
# no negative-index wrap-around for unsigned integers, so LLVM vectorises the width-4 rows); the
# other axes wrap with one compare per row.
#
# _stencil runs four simple loops over the M*d coordinates, each of which LLVM vectorises (except
# the cosine kernel's sin/cos): the range check, the wrap into [0, N) grid units with the kernel's
# square root, the weights, the base indices.  The weights use the arithmetic of
# :func:`stencil_weights`, so they equal stencil_weights(kid, s) bitwise at the wrapped position s.
# (Computing the stencil inside the spread loop instead, point by point, measured slower: that
# loop cannot be vectorised.)


@numba.njit(cache=True, fastmath=False)
def _check(Xf, lim):
    """True if some |x| > lim or x is not finite (NaN fails the comparison)."""
    bad = False
    for i in range(Xf.shape[0]):
        bad |= not (abs(Xf[i]) <= lim)
    return bad


@numba.njit(cache=True, fastmath=False)
def _stencil(X, inv_h, N, kid, lim, S, Q, base, wts):
    """base[k, a] (wrapped) and wts[k, a, :] of every point; return False (nothing written) if X is bad."""
    M = X.shape[0]
    d = X.shape[1]
    Xf = X.reshape(M * d)
    if _check(Xf, lim):
        return False
    n = M * d
    fN = float(N)
    inv_N = 1.0 / fN
    # 1. s in [0, N) grid units and the square root of the kernel (vectorised)
    if kid == 1:
        for i in range(n):
            s = Xf[i] * inv_h
            s = s - fN * np.floor(s * inv_N)
            s = s + fN if s < 0.0 else s
            s = s - fN if s >= fN else s
            S[i] = s
            r = s - np.floor(s - 0.5) - 1.0
            Q[i] = math.sqrt(max(1.0 - 3.0 * r * r, 0.0))
    else:
        for i in range(n):
            s = Xf[i] * inv_h
            s = s - fN * np.floor(s * inv_N)
            s = s + fN if s < 0.0 else s
            s = s - fN if s >= fN else s
            S[i] = s
            r0 = s - np.floor(s)
            Q[i] = math.sqrt(max(1.0 + 4.0 * r0 - 4.0 * r0 * r0, 0.0))
    # 2. the weights (the formulas of stencil_weights), one loop per kernel, flat indices
    W = wts.reshape(n * wts.shape[2])
    if kid == 0:
        for i in range(n):
            s = S[i]
            q = Q[i]
            r0 = s - np.floor(s)
            W[4 * i] = (3.0 - 2.0 * r0 - q) * 0.125
            W[4 * i + 1] = (3.0 - 2.0 * r0 + q) * 0.125
            W[4 * i + 2] = (1.0 + 2.0 * r0 + q) * 0.125
            W[4 * i + 3] = (1.0 + 2.0 * r0 - q) * 0.125
    elif kid == 1:
        for i in range(n):
            s = S[i]
            q = Q[i]
            r = s - np.floor(s - 0.5) - 1.0
            W[3 * i] = (2.0 - 3.0 * r - q) / 6.0
            W[3 * i + 1] = (1.0 + q) / 3.0
            W[3 * i + 2] = (2.0 + 3.0 * r - q) / 6.0
    else:
        for i in range(n):
            s = S[i]
            r0 = s - np.floor(s)
            c = math.cos(0.5 * math.pi * r0)
            sn = math.sin(0.5 * math.pi * r0)
            W[4 * i] = (1.0 - sn) * 0.25
            W[4 * i + 1] = (1.0 + c) * 0.25
            W[4 * i + 2] = (1.0 + sn) * 0.25
            W[4 * i + 3] = (1.0 - c) * 0.25
    # 3. the wrapped base index: floor(s) - 1 (4-point kernels), floor(s - 1/2) (peskin3), >= -1
    B = base.reshape(n)
    sh = 0.5 if kid == 1 else 0.0
    off = np.int32(0) if kid == 1 else np.int32(1)
    iN = np.int32(N)
    for i in range(n):
        b = np.int32(np.floor(S[i] - sh)) - off
        B[i] = b + iN if b < 0 else b
    return True


@numba.njit(cache=True, fastmath=False)
def _spread2(F, base, wts, scale, f):
    N0 = f.shape[1]
    N = f.shape[2]
    for c in range(2):
        for i in range(N0):
            for j in range(N):
                f[c, i, j] = 0.0
    M = F.shape[0]
    w = wts.shape[2]
    u0 = np.uint64(0)
    u1 = np.uint64(1)
    u2 = np.uint64(2)
    u3 = np.uint64(3)
    for k in range(M):
        b0 = base[k, 0]
        b1 = base[k, 1]
        F0 = F[k, 0] * scale
        F1 = F[k, 1] * scale
        if b1 + w <= N:
            j = np.uint64(b1)
            if w == 4:
                y0 = wts[k, 1, 0]
                y1 = wts[k, 1, 1]
                y2 = wts[k, 1, 2]
                y3 = wts[k, 1, 3]
                for a in range(4):
                    ia = b0 + a
                    if ia >= N0:
                        ia -= N0
                    i = np.uint64(ia)
                    wa = wts[k, 0, a]
                    g0 = F0 * wa
                    g1 = F1 * wa
                    f[u0, i, j] += g0 * y0
                    f[u0, i, j + u1] += g0 * y1
                    f[u0, i, j + u2] += g0 * y2
                    f[u0, i, j + u3] += g0 * y3
                    f[u1, i, j] += g1 * y0
                    f[u1, i, j + u1] += g1 * y1
                    f[u1, i, j + u2] += g1 * y2
                    f[u1, i, j + u3] += g1 * y3
            else:                                      # w == 3
                y0 = wts[k, 1, 0]
                y1 = wts[k, 1, 1]
                y2 = wts[k, 1, 2]
                for a in range(3):
                    ia = b0 + a
                    if ia >= N0:
                        ia -= N0
                    i = np.uint64(ia)
                    wa = wts[k, 0, a]
                    g0 = F0 * wa
                    g1 = F1 * wa
                    f[u0, i, j] += g0 * y0
                    f[u0, i, j + u1] += g0 * y1
                    f[u0, i, j + u2] += g0 * y2
                    f[u1, i, j] += g1 * y0
                    f[u1, i, j + u1] += g1 * y1
                    f[u1, i, j + u2] += g1 * y2
        else:                                          # the stencil crosses the seam of the last axis
            for a in range(w):
                ia = b0 + a
                if ia >= N0:
                    ia -= N0
                wa = wts[k, 0, a]
                g0 = F0 * wa
                g1 = F1 * wa
                for b in range(w):
                    jb = b1 + b
                    if jb >= N:
                        jb -= N
                    wb = wts[k, 1, b]
                    f[0, ia, jb] += g0 * wb
                    f[1, ia, jb] += g1 * wb


@numba.njit(cache=True, fastmath=False)
def _interp2(u, base, wts, U):
    N0 = u.shape[1]
    N = u.shape[2]
    M = U.shape[0]
    w = wts.shape[2]
    u0 = np.uint64(0)
    u1 = np.uint64(1)
    u2 = np.uint64(2)
    u3 = np.uint64(3)
    for k in range(M):
        b0 = base[k, 0]
        b1 = base[k, 1]
        s0 = 0.0
        s1 = 0.0
        if b1 + w <= N:
            j = np.uint64(b1)
            if w == 4:
                y0 = wts[k, 1, 0]
                y1 = wts[k, 1, 1]
                y2 = wts[k, 1, 2]
                y3 = wts[k, 1, 3]
                for a in range(4):
                    ia = b0 + a
                    if ia >= N0:
                        ia -= N0
                    i = np.uint64(ia)
                    t0 = u[u0, i, j] * y0 + u[u0, i, j + u1] * y1 + u[u0, i, j + u2] * y2 + u[u0, i, j + u3] * y3
                    t1 = u[u1, i, j] * y0 + u[u1, i, j + u1] * y1 + u[u1, i, j + u2] * y2 + u[u1, i, j + u3] * y3
                    wa = wts[k, 0, a]
                    s0 += t0 * wa
                    s1 += t1 * wa
            else:                                      # w == 3
                y0 = wts[k, 1, 0]
                y1 = wts[k, 1, 1]
                y2 = wts[k, 1, 2]
                for a in range(3):
                    ia = b0 + a
                    if ia >= N0:
                        ia -= N0
                    i = np.uint64(ia)
                    t0 = u[u0, i, j] * y0 + u[u0, i, j + u1] * y1 + u[u0, i, j + u2] * y2
                    t1 = u[u1, i, j] * y0 + u[u1, i, j + u1] * y1 + u[u1, i, j + u2] * y2
                    wa = wts[k, 0, a]
                    s0 += t0 * wa
                    s1 += t1 * wa
        else:
            for a in range(w):
                ia = b0 + a
                if ia >= N0:
                    ia -= N0
                t0 = 0.0
                t1 = 0.0
                for b in range(w):
                    jb = b1 + b
                    if jb >= N:
                        jb -= N
                    wb = wts[k, 1, b]
                    t0 += u[0, ia, jb] * wb
                    t1 += u[1, ia, jb] * wb
                wa = wts[k, 0, a]
                s0 += t0 * wa
                s1 += t1 * wa
        U[k, 0] = s0
        U[k, 1] = s1


@numba.njit(cache=True, fastmath=False)
def _spread3(F, base, wts, scale, f):
    N0 = f.shape[1]
    N1 = f.shape[2]
    N = f.shape[3]
    for c in range(3):
        for i in range(N0):
            for j in range(N1):
                for l in range(N):
                    f[c, i, j, l] = 0.0
    M = F.shape[0]
    w = wts.shape[2]
    u0 = np.uint64(0)
    u1 = np.uint64(1)
    u2 = np.uint64(2)
    u3 = np.uint64(3)
    for k in range(M):
        b0 = base[k, 0]
        b1 = base[k, 1]
        b2 = base[k, 2]
        F0 = F[k, 0] * scale
        F1 = F[k, 1] * scale
        F2 = F[k, 2] * scale
        fast = b2 + w <= N
        l = np.uint64(b2)
        z0 = wts[k, 2, 0]
        z1 = wts[k, 2, 1]
        z2 = wts[k, 2, 2]
        z3 = wts[k, 2, 3] if w == 4 else 0.0
        for a in range(w):
            ia = b0 + a
            if ia >= N0:
                ia -= N0
            i = np.uint64(ia)
            wa = wts[k, 0, a]
            for b in range(w):
                jb = b1 + b
                if jb >= N1:
                    jb -= N1
                j = np.uint64(jb)
                wab = wa * wts[k, 1, b]
                g0 = F0 * wab
                g1 = F1 * wab
                g2 = F2 * wab
                if fast and w == 4:
                    f[u0, i, j, l] += g0 * z0
                    f[u0, i, j, l + u1] += g0 * z1
                    f[u0, i, j, l + u2] += g0 * z2
                    f[u0, i, j, l + u3] += g0 * z3
                    f[u1, i, j, l] += g1 * z0
                    f[u1, i, j, l + u1] += g1 * z1
                    f[u1, i, j, l + u2] += g1 * z2
                    f[u1, i, j, l + u3] += g1 * z3
                    f[u2, i, j, l] += g2 * z0
                    f[u2, i, j, l + u1] += g2 * z1
                    f[u2, i, j, l + u2] += g2 * z2
                    f[u2, i, j, l + u3] += g2 * z3
                elif fast:                             # w == 3
                    f[u0, i, j, l] += g0 * z0
                    f[u0, i, j, l + u1] += g0 * z1
                    f[u0, i, j, l + u2] += g0 * z2
                    f[u1, i, j, l] += g1 * z0
                    f[u1, i, j, l + u1] += g1 * z1
                    f[u1, i, j, l + u2] += g1 * z2
                    f[u2, i, j, l] += g2 * z0
                    f[u2, i, j, l + u1] += g2 * z1
                    f[u2, i, j, l + u2] += g2 * z2
                else:
                    for c in range(w):
                        lc = b2 + c
                        if lc >= N:
                            lc -= N
                        wc = wts[k, 2, c]
                        f[0, ia, jb, lc] += g0 * wc
                        f[1, ia, jb, lc] += g1 * wc
                        f[2, ia, jb, lc] += g2 * wc


@numba.njit(cache=True, fastmath=False)
def _interp3(u, base, wts, U):
    N0 = u.shape[1]
    N1 = u.shape[2]
    N = u.shape[3]
    M = U.shape[0]
    w = wts.shape[2]
    u0 = np.uint64(0)
    u1 = np.uint64(1)
    u2 = np.uint64(2)
    u3 = np.uint64(3)
    for k in range(M):
        b0 = base[k, 0]
        b1 = base[k, 1]
        b2 = base[k, 2]
        fast = b2 + w <= N
        l = np.uint64(b2)
        z0 = wts[k, 2, 0]
        z1 = wts[k, 2, 1]
        z2 = wts[k, 2, 2]
        z3 = wts[k, 2, 3] if w == 4 else 0.0
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for a in range(w):
            ia = b0 + a
            if ia >= N0:
                ia -= N0
            i = np.uint64(ia)
            wa = wts[k, 0, a]
            for b in range(w):
                jb = b1 + b
                if jb >= N1:
                    jb -= N1
                j = np.uint64(jb)
                wab = wa * wts[k, 1, b]
                if fast and w == 4:
                    t0 = u[u0, i, j, l] * z0 + u[u0, i, j, l + u1] * z1 + u[u0, i, j, l + u2] * z2 + u[u0, i, j, l + u3] * z3
                    t1 = u[u1, i, j, l] * z0 + u[u1, i, j, l + u1] * z1 + u[u1, i, j, l + u2] * z2 + u[u1, i, j, l + u3] * z3
                    t2 = u[u2, i, j, l] * z0 + u[u2, i, j, l + u1] * z1 + u[u2, i, j, l + u2] * z2 + u[u2, i, j, l + u3] * z3
                elif fast:                             # w == 3
                    t0 = u[u0, i, j, l] * z0 + u[u0, i, j, l + u1] * z1 + u[u0, i, j, l + u2] * z2
                    t1 = u[u1, i, j, l] * z0 + u[u1, i, j, l + u1] * z1 + u[u1, i, j, l + u2] * z2
                    t2 = u[u2, i, j, l] * z0 + u[u2, i, j, l + u1] * z1 + u[u2, i, j, l + u2] * z2
                else:
                    t0 = 0.0
                    t1 = 0.0
                    t2 = 0.0
                    for c in range(w):
                        lc = b2 + c
                        if lc >= N:
                            lc -= N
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

    ``kernel`` is a name from :data:`fem_poroib.fluid.kernels.KERNELS` (default
    ``"peskin4"``); ``comm`` an optional mpi4py communicator over which
    :meth:`spread` sums the replicated grid.
    """

    @property
    def comm(self):
        """The communicator over which :meth:`spread` sums the replicated grid (None: no sum)."""
        return self._comm

    @comm.setter
    def comm(self, comm):
        self._comm = comm
        self._comm_size = _comm_size(comm)

    def __init__(self, grid, kernel="peskin4", comm=None):
        if not isinstance(grid, PeriodicGrid):
            raise ParameterError("grid", "must be a PeriodicGrid", type(grid).__name__)
        self.grid = grid
        self.kernel = get_kernel(kernel)
        self.comm = comm
        d = grid.dim
        if self.kernel.width != (3 if self.kernel.kid == 1 else 4):      # what the compiled loops assume
            raise ParameterError("kernel", "width must be 3 for peskin3 (kid 1) and 4 otherwise",
                                 self.kernel.width)
        self._dim = d
        self._N = grid.N
        self._kid = self.kernel.kid
        self._inv_h = 1.0 / grid.h
        self._lim = 1e12 * grid.L
        self._alloc(0)
        self._M = 0
        self._ready = False
        self._spread_k = _spread2 if d == 2 else _spread3
        self._interp_k = _interp2 if d == 2 else _interp3
        self._scale = 1.0 / grid.h ** d
        self._F_shape = (0, d)
        self._U_shape = (0, d)

    def _alloc(self, cap):
        d, w = self._dim, self.kernel.width
        self._base_buf = np.zeros((cap, d), dtype=np.int32)
        self._wts_buf = np.zeros((cap, d, w), dtype=np.float64)
        self._tmp = np.zeros((2, cap * d), dtype=np.float64)

    @property
    def num_points(self):
        """Number of Lagrangian points of the current :meth:`set_points` call."""
        return self._M

    def set_points(self, X, strict=True):
        """Set the Lagrangian positions X (M, d) and compute their stencils (base indices and weights).

        Returns True if every point was placed.  A NaN/Inf or absurdly far point is a
        ParameterError; with ``strict=False`` (inside a run, where raising on one rank only would
        leave the others waiting) the points contribute nothing and False is returned, for the
        run's state check to report.
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        d = self._dim
        if X.ndim != 2 or X.shape[1] != d:
            raise ParameterError("X", f"must be an array of shape (M, {d})", X.shape)
        M = X.shape[0]
        if M > self._base_buf.shape[0]:
            self._alloc(max(M, int(1.25 * self._base_buf.shape[0])))
        base = self._base_buf[:M]
        wts = self._wts_buf[:M]
        placed = _stencil(X, self._inv_h, self._N, self._kid, self._lim, self._tmp[0], self._tmp[1], base, wts)
        if not placed:
            if not strict:  # a run blowing up: no contributions from these points; state_check reports it
                base[:] = 0
                wts[:] = 0.0
            else:
                self._ready = False                          # the previous points are gone as well
                self._M = 0
                check(False, "X", "positions must be finite and within 1e12 box lengths of the origin",
                      float(np.abs(X).max()))
        self._M = M
        self._base = base
        self._wts = wts
        self._F_shape = self._U_shape = (M, d)
        self._ready = True
        return placed

    def spread(self, F, out=None):
        """Grid force density f (d, N, .., N) from the nodal forces F (M, d) at the current points."""
        if not self._ready:
            raise ParameterError("X", "set_points must be called before spread/interpolate", None)
        F = np.ascontiguousarray(F, dtype=np.float64)
        if F.shape != self._F_shape:
            raise ParameterError("F", f"must have shape ({self._M}, {self._dim})", F.shape)
        if out is None:
            out = empty_grid(self.grid.vector_shape)         # aligned: the FFTW plans take it as is
        elif (not isinstance(out, np.ndarray) or out.shape != self.grid.vector_shape
              or out.dtype != np.float64 or not out.flags.c_contiguous):
            raise ParameterError("out", f"must be a C-contiguous float64 array of shape {self.grid.vector_shape}",
                                 getattr(out, "shape", out))
        self._spread_k(F, self._base, self._wts, self._scale, out)
        if self._comm_size > 1:
            from mpi4py import MPI
            self.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out

    def interpolate(self, u, out=None):
        """Values U (M, d) at the current points of the grid field u (d, N, .., N)."""
        if not self._ready:
            raise ParameterError("X", "set_points must be called before spread/interpolate", None)
        u = np.ascontiguousarray(u, dtype=np.float64)
        if u.shape != self.grid.vector_shape:
            raise ParameterError("u", f"must have shape {self.grid.vector_shape}", u.shape)
        if out is None:
            out = np.empty(self._U_shape, dtype=np.float64)
        elif (not isinstance(out, np.ndarray) or out.shape != self._U_shape or out.dtype != np.float64
              or not out.flags.c_contiguous):
            raise ParameterError("out", f"must be a C-contiguous float64 array of shape ({self._M}, {self._dim})",
                                 getattr(out, "shape", out))
        self._interp_k(u, self._base, self._wts, out)
        return out
