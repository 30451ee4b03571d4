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
wrapped modulo N.  ``set_points`` computes, once per set of positions, the
stencil with the kernel's compiled pass (:func:`fem_poroib.fluid.kernels.stencil`,
where every kernel formula lives): one wrapped base index per point and axis
(int32) and the ``width`` 1-D kernel weights per point and axis; ``spread`` and
``interpolate`` reuse them in either order.  Along the last (contiguous) grid
axis a stencil is wrapped only when it crosses the periodic seam (checked once
per point); otherwise its rows are contiguous and the compiled loops use
unsigned indices, which numba does not wrap-around check, so that LLVM
vectorises them.

:class:`StencilTransfer` is what every transfer shares (the grid and kernel checks,
the stencil pass into buffers reused from call to call, the number of points, the
check that ``set_points`` came first); :class:`Transfer` is the replicated grid's, and
:class:`fem_poroib.fluid.distributed.BlockTransfer` the distributed grid's.  The
compiled loops :func:`spread_2d`, :func:`interpolate_2d`, :func:`spread_3d` and
:func:`interpolate_3d` take the stencil and a grid array of any size (the
replicated grid, or one rank's block padded with ghost planes).

Parallel use of :class:`Transfer`: the grid is replicated on every rank; each rank
sets only the points it owns, and :meth:`Transfer.spread` sums the ranks' grids
with an in-place ``Allreduce(SUM)`` when ``comm.size > 1``.  Interpolation is local.
"""

import numba
import numpy as np
from mpi4py import MPI

from ..errors import ParameterError, check
from .kernels import DEFAULT_KERNEL, get_kernel
from .stokes import PeriodicGrid, empty_grid

__all__ = ["StencilTransfer", "Transfer", "LOOP_WIDTHS", "spread_2d", "interpolate_2d", "spread_3d",
           "interpolate_3d"]


# --- compiled loops -------------------------------------------------------------------------------
# The stencil of a point is stored as ONE wrapped base index per axis (int32, in [0, N)) and the
# ``width`` weights per axis; its nodes along an axis are base, base+1, .., base+width-1, wrapped
# modulo N only where base + width > N.  The sizes are read per axis from the grid array, so the
# same loops spread into one rank's x-slab padded with ghost planes (fem_poroib.fluid.distributed), whose
# base indices along x are local and never wrap.  That is checked once per point for the last (contiguous)
# axis, whose innermost loop then runs over contiguous memory with unsigned indices (numba adds
# no negative-index wrap-around for unsigned integers, so LLVM vectorises the width-4 rows); the
# other axes wrap with one compare per row.
#
# Deliberate specialisations (they read alike and are kept apart for speed):
# * each loop writes out the contiguous rows of width 4 and of width 3 along the last axis.  A loop
#   over the width (a run-time number) in their place is neither unrolled nor vectorised: the 2-D
#   spread of 12000 points on 128² measured 403 against 136 µs.  So the loops take widths 3 and 4
#   only (LOOP_WIDTHS); a kernel of another width needs its rows written out here as well;
# * the 2-D and 3-D loops are separate functions: a 2-D grid run through the 3-D loops as a grid of
#   one plane would visit w times the nodes (the unit axis's stencil) and round differently.

LOOP_WIDTHS = (3, 4)


@numba.njit(cache=True, fastmath=False)
def spread_2d(F, base, wts, scale, f):
    """Eq. (10) into a 2-D grid array f (2, n0, n1), zeroed first (scale = 1/h^2):

    f[:, x] = scale sum_k F[k] prod_a wts[k, a, x_a - base[k, a]], x_a - base[k, a] taken modulo n_a.
    """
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
def interpolate_2d(u, base, wts, U):
    """Eq. (11) from a 2-D grid array u (2, n0, n1): U[k] = sum_x u[:, x] prod_a wts[k, a, x_a - base[k, a]]."""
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
def spread_3d(F, base, wts, scale, f):
    """Eq. (10) into a 3-D grid array f (3, n0, n1, n2), zeroed first (as spread_2d; scale = 1/h^3)."""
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
def interpolate_3d(u, base, wts, U):
    """Eq. (11) from a 3-D grid array u (3, n0, n1, n2), as interpolate_2d."""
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


LOOPS = {2: (spread_2d, interpolate_2d), 3: (spread_3d, interpolate_3d)}  # grid dimension: (spread, interpolate)


class StencilTransfer:
    """The part of spreading (eq. 10) and interpolation (eq. 11) every layout of the grid shares.

    It checks the grid and the kernel once, holds the constants of the stencil pass (1/h, the
    1e12 L bound on positions, the 1/h^d of eq. 10) and the compiled loops of the grid's
    dimension, computes stencils into buffers reused from call to call (:meth:`_stencil`),
    and knows how many points the last ``set_points`` had and whether there was one (``_ready``).  A
    subclass implements ``set_points(X, strict=True)`` (returning True if every point was
    placed), ``spread`` and ``interpolate``: :class:`Transfer` on the replicated grid,
    :class:`fem_poroib.fluid.distributed.BlockTransfer` on slabs and pencils.
    """

    def __init__(self, grid, kernel=DEFAULT_KERNEL):
        if not isinstance(grid, PeriodicGrid):
            raise ParameterError("grid", "must be a PeriodicGrid", type(grid).__name__)
        self.grid = grid
        self.kernel = get_kernel(kernel)
        if self.kernel.width not in LOOP_WIDTHS:
            raise ParameterError("kernel", "width must be 3 or 4 (the widths the compiled spread and interpolation "
                                 "loops are written for)", self.kernel.width)
        self.kernel.check_compiled()
        d = grid.dim
        self._inv_h = 1.0 / grid.h
        self._lim = 1e12 * grid.L
        self._scale = 1.0 / grid.h ** d
        self._spread_loop, self._interp_loop = LOOPS[d]
        self._vector_shape = grid.vector_shape
        self._alloc(0)
        self._M = 0
        self._ready = False

    def _alloc(self, cap):
        d, w = self.grid.dim, self.kernel.width
        self._base_buf = np.zeros((cap, d), dtype=np.int32)
        self._wts_buf = np.zeros((cap, d, w), dtype=np.float64)
        self._S = np.zeros(cap * d)  # the stencil pass's work arrays
        self._Q = np.zeros(cap * d)
        self._views = (-1, None, None)  # (M, base, wts): the buffers' first M rows, kept while M does not change

    def _stencil(self, X):
        """(X, placed, base, wts): the stencils of the points X (M, d), views of the buffers valid until the next call.

        X is returned as a C-contiguous float64 array (a ParameterError if it is not (M, d));
        ``placed`` is False if a point is not finite or absurdly far (nothing is then written).
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.grid.dim:
            raise ParameterError("X", f"must be an array of shape (M, {self.grid.dim})", X.shape)
        M = X.shape[0]
        if M != self._views[0]:
            if M > self._base_buf.shape[0]:
                self._alloc(max(M, int(1.25 * self._base_buf.shape[0])))
            self._views = (M, self._base_buf[:M], self._wts_buf[:M])
        _, base, wts = self._views
        placed = self.kernel.stencil(X, self._inv_h, self.grid.N, self._lim, base, wts, self._S, self._Q)
        return X, placed, base, wts

    def _lost(self, value):
        """Forget the points (the previous ones are gone as well) and raise the ParameterError for a bad position."""
        self._ready = False
        self._M = 0
        check(False, "X", "positions must be finite and within 1e12 box lengths of the origin", value)

    def _placed(self, M, base, wts):
        """The stencils ``spread`` and ``interpolate`` use from now on, for the M points of ``set_points``."""
        self._M = M
        self._base = base
        self._wts = wts
        self._ready = True

    @property
    def num_points(self):
        """Number of Lagrangian points passed to the last ``set_points`` (this rank's, on a distributed grid)."""
        return self._M

    @staticmethod
    def _no_points():
        """Raise the error of a spread or interpolate before any ``set_points`` (callers test ``_ready`` inline)."""
        raise ParameterError("X", "set_points must be called before spread/interpolate", None)

    @staticmethod
    def _checked_out(out, shape):
        """``out``, checked to be a C-contiguous float64 array of that shape (a ParameterError if not)."""
        if (not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float64
                or not out.flags.c_contiguous):
            raise ParameterError("out", f"must be a C-contiguous float64 array of shape {shape}",
                                 getattr(out, "shape", out))
        return out

    def _forces(self, F):
        """F as a C-contiguous float64 array, checked to be one force per point of the last ``set_points``."""
        if not self._ready:
            self._no_points()
        F = np.ascontiguousarray(F, dtype=np.float64)
        if F.shape != (self._M, self.grid.dim):
            raise ParameterError("F", f"must have shape ({self._M}, {self.grid.dim})", F.shape)
        return F


class Transfer(StencilTransfer):
    """Spreading (eq. 10) and interpolation (eq. 11) on a :class:`PeriodicGrid` every rank holds whole.

    ``kernel`` is a name from :data:`fem_poroib.fluid.kernels.KERNELS` (default
    :data:`~fem_poroib.fluid.kernels.DEFAULT_KERNEL`) or a DeltaKernel; ``comm`` an optional
    mpi4py communicator over which :meth:`spread` sums the replicated grid.
    """

    def __init__(self, grid, kernel=DEFAULT_KERNEL, comm=None):
        super().__init__(grid, kernel)
        self.comm = comm

    @property
    def comm(self):
        """The communicator over which :meth:`spread` sums the replicated grid (None: no sum)."""
        return self._comm

    @comm.setter
    def comm(self, comm):
        self._comm = comm
        self._reduce = comm is not None and comm.size > 1

    def set_points(self, X, strict=True):
        """Set the Lagrangian positions X (M, d) and compute their stencils (base indices and weights).

        Returns True if every point was placed.  A NaN/Inf or absurdly far point is a
        ParameterError; with ``strict=False`` (inside a run, where raising on one rank only would
        leave the others waiting) the points contribute nothing and False is returned, for the
        run's state check to report.
        """
        X, placed, base, wts = self._stencil(X)
        if not placed:
            if strict:
                self._lost(float(np.abs(X).max()))
            base[:] = 0  # a run blowing up: no contributions from these points; state_check reports it
            wts[:] = 0.0
        self._placed(X.shape[0], base, wts)
        return placed

    def spread(self, F, out=None):
        """Grid force density f (d, N, .., N) from the nodal forces F (M, d) at the current points."""
        F = self._forces(F)
        shape = self._vector_shape
        out = empty_grid(shape) if out is None else self._checked_out(out, shape)  # aligned: FFTW takes it as is
        self._spread_loop(F, self._base, self._wts, self._scale, out)
        if self._reduce:
            self.comm.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out

    def interpolate(self, u, out=None):
        """Values U (M, d) at the current points of the grid field u (d, N, .., N)."""
        if not self._ready:
            self._no_points()
        u = np.ascontiguousarray(u, dtype=np.float64)
        if u.shape != self._vector_shape:
            raise ParameterError("u", f"must have shape {self._vector_shape}", u.shape)
        shape = (self._M, self.grid.dim)
        out = np.empty(shape) if out is None else self._checked_out(out, shape)
        self._interp_loop(u, self._base, self._wts, out)
        return out
