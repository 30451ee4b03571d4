"""Distributed-memory grids: each rank holds one block of the periodic grid (mpi4py-fft).

:class:`DistributedStokes` is the Stokes solver.  The replicated solver
(:class:`fem_poroib.fluid.StokesFFT`) gives every rank the whole grid; here the grid is cut
into slabs along x (``PFFT`` with a one-dimensional processor grid) or, in 3-D, into pencils
along x and y (a two-dimensional one: slabs stop at N ranks, pencils at N²), each rank
transforms its block and the transposes are mpi4py-fft's.  The spectral operator is the replicated solver's,
applied to the local block of wavenumbers:

    û = (I − k kᵀ/|k|²) f̂ / (μ |k|²),   p̂ = −i k·f̂/|k|²,   û(0) = 0, Nyquist modes dropped,

so both solvers give the same velocity to rounding (tested under ``mpirun -n 2``).

`BlockTransfer` is spreading (eq. 10) and interpolation (eq. 11) onto these blocks.  A
Lagrangian point's stencil covers the planes base .. base + w − 1 along each axis (w the
kernel's width; base as in :mod:`fem_poroib.fluid.transfer`); the rank whose block holds
``base`` is the point's *home*.  At each :meth:`BlockTransfer.set_points` every rank sends the
points it owns (the network's dolfinx partition, which knows nothing of blocks) to their homes
(one ``Alltoallv`` of the positions); a home spreads into its block padded with w − 1 ghost
planes above it along each cut axis and sends the ghost planes to the next rank along that
axis, which adds them to its first planes (periodic: the last rank's go to the first).
Interpolation is the reverse: a rank receives the next ranks' first w − 1 planes of u into its
ghost planes, interpolates at the points it is home to and returns each value to the point's
owner.  So only ghost layers and the points a rank does not own near its block travel; no rank
ever holds more of the grid than its block and its ghost planes.  What it shares with the
replicated transfer (the checks, the stencil pass into reused buffers, the compiled loops,
which read the padded block's shape) is :class:`fem_poroib.fluid.transfer.StencilTransfer`.

``python3 -m mpi4py_fft`` is Debian's python3-mpi4py-fft.
"""

import time

import numba
import numpy as np
from mpi4py import MPI

from ..errors import ParameterError, check
from .kernels import DEFAULT_KERNEL
from .stokes import empty_grid
from .transfer import StencilTransfer

__all__ = ["DistributedStokes", "BlockTransfer", "DECOMPOSITIONS", "available"]


def available():
    """True if mpi4py-fft imports (the distributed grid's FFTs; imported only when used: it is optional)."""
    try:
        import mpi4py_fft  # noqa: F401
    except ImportError:
        return False
    return True


# --- the spectral operator on this rank's block, compiled: one pass, no temporaries --------------------
#   div = k·f̂/|k|²,  p̂ = −i div,  û = (f̂ − k div)/(μ|k|²);  k = 0 and the Nyquist planes give 0.


@numba.njit(cache=True)
def _project3(fh, kx, ky, kz, okx, oky, okz, inv_mu, ph, want_p):
    n0, n1, n2 = fh.shape[1], fh.shape[2], fh.shape[3]
    for i in range(n0):
        a = kx[i]
        for j in range(n1):
            b = ky[j]
            oab = okx[i] * oky[j]
            for m in range(n2):
                c = kz[m]
                k2 = a * a + b * b + c * c
                inv = oab * okz[m] / k2 if k2 > 0.0 else 0.0
                f0 = fh[0, i, j, m]
                f1 = fh[1, i, j, m]
                f2 = fh[2, i, j, m]
                div = (a * f0 + b * f1 + c * f2) * inv
                if want_p:
                    ph[i, j, m] = -1j * div
                w = inv * inv_mu
                fh[0, i, j, m] = (f0 - a * div) * w
                fh[1, i, j, m] = (f1 - b * div) * w
                fh[2, i, j, m] = (f2 - c * div) * w


@numba.njit(cache=True)
def _project2(fh, kx, ky, okx, oky, inv_mu, ph, want_p):
    n0, n1 = fh.shape[1], fh.shape[2]
    for i in range(n0):
        a = kx[i]
        for j in range(n1):
            b = ky[j]
            k2 = a * a + b * b
            inv = okx[i] * oky[j] / k2 if k2 > 0.0 else 0.0
            f0 = fh[0, i, j]
            f1 = fh[1, i, j]
            div = (a * f0 + b * f1) * inv
            if want_p:
                ph[i, j] = -1j * div
            w = inv * inv_mu
            fh[0, i, j] = (f0 - a * div) * w
            fh[1, i, j] = (f1 - b * div) * w


DECOMPOSITIONS = ("slabs", "pencils")  # how a distributed grid is cut: along x, or along x and y (3-D)


class DistributedStokes:
    """μ Δu − ∇p + f = 0, ∇·u = 0 on a :class:`~fem_poroib.fluid.PeriodicGrid`, the grid in blocks.

    ``decomposition="slabs"`` cuts the grid along x (at most N ranks); ``"pencils"`` (3-D) cuts it
    along x and y on a P × Q grid of ranks that MPI chooses (at most N² ranks; on 2 ranks it is
    the slabs' 2 × 1).  ``cut_axes`` are the axes cut.  ``solve(f)`` takes this rank's block of the
    force density, shape ``(d,) + local_shape``, and returns the block of the velocity;
    ``local_slice`` says which part of the global grid it is, ``scatter``/``gather`` convert to and
    from a global array (for tests and output).
    """

    def __init__(self, grid, mu, comm, decomposition="slabs"):
        if not available():
            raise ParameterError("grid", "the distributed grid needs mpi4py-fft (Debian: python3-mpi4py-fft); "
                                 "use the replicated grid", "distributed")
        from mpi4py_fft import PFFT, newDistArray  # optional: imported only for a distributed grid

        check(np.isfinite(mu) and mu > 0, "mu", "fluid viscosity must be > 0", mu)
        check(decomposition in DECOMPOSITIONS, "decomposition", f"must be one of {', '.join(DECOMPOSITIONS)}",
              decomposition)
        check(decomposition == "slabs" or grid.dim == 3, "fluid.layout", "pencils cut a 3-D grid; a 2-D grid "
              "is cut in slabs (layout distributed)", decomposition)
        self.grid, self.mu, self.comm = grid, float(mu), comm
        self.decomposition = decomposition
        d, N = grid.dim, grid.N
        self.cut_axes = (0,) if decomposition == "slabs" else (0, 1)
        procs = (-1,) * len(self.cut_axes) + (1,) * (d - len(self.cut_axes))
        # collapse: the axes a block holds whole are one multi-dimensional FFTW plan, not one plan per
        # axis with copies between (3x faster at 128³: 21 against 66 ms per forward + inverse pair)
        self.fft = PFFT(comm, grid.shape, axes=tuple(range(d)), dtype=np.float64, grid=procs, collapse=True)
        self.local_slice = self.fft.local_slice(False)
        spectral = self.fft.local_slice(True)
        self.local_shape = tuple(s.stop - s.start for s in self.local_slice)
        self._f = newDistArray(self.fft, False)
        self._fh = np.empty((d,) + self.fft.shape(True), dtype=np.complex128)  # the d spectra, one array
        self._ph = np.empty((1,) * d, dtype=np.complex128)  # the pressure's spectrum, when asked for
        full, half = grid.wavenumbers()
        axes = [full] * (d - 1) + [half]
        # this rank's block of wavenumbers along each axis, and 1/0 for the modes kept (the replicated
        # solver drops the Nyquist planes; k = 0 is dropped by the kernel)
        self._k = [np.ascontiguousarray(a[s]) for a, s in zip(axes, spectral)]
        self._ok = [np.ascontiguousarray((np.arange(len(a))[s] != N // 2).astype(np.float64))
                    for a, s in zip(axes, spectral)]
        self._project = _project2 if d == 2 else _project3

    backend = "mpi4py-fft"

    def solve(self, f, pressure=False):
        """This rank's block of u for its block of f, with ``pressure=True`` (u, p) (collective)."""
        d = self.grid.dim
        f = np.asarray(f, dtype=np.float64)
        if f.shape != (d,) + self.local_shape:
            raise ParameterError("f", f"must be this rank's block, shape {(d,) + self.local_shape}", f.shape)
        fh = self._fh
        for c in range(d):
            self._f[:] = f[c]
            self.fft.forward(self._f, fh[c])  # normalised: backward is the plain inverse
        if pressure and self._ph.shape != fh.shape[1:]:
            self._ph = np.empty(fh.shape[1:], dtype=np.complex128)
        self._project(fh, *self._k, *self._ok, 1.0 / self.mu, self._ph, pressure)  # compiled, in place
        u = np.empty_like(f)
        for c in range(d):
            self.fft.backward(fh[c], self._f)
            u[c] = self._f
        if not pressure:
            return u
        self.fft.backward(self._ph, self._f)
        return u, self._f.copy()

    def scatter(self, f_global):
        """This rank's block of a global (d, N, .., N) array."""
        return np.ascontiguousarray(f_global[(slice(None),) + tuple(self.local_slice)])

    def gather(self, u_local, root=0):
        """The global array from every rank's block, on ``root`` (None elsewhere; collective)."""
        pieces = self.comm.gather((tuple((s.start, s.stop) for s in self.local_slice), u_local), root=root)
        if self.comm.rank != root:
            return None
        out = np.empty((self.grid.dim,) + self.grid.shape)
        for bounds, piece in pieces:
            out[(slice(None),) + tuple(slice(a, b) for a, b in bounds)] = piece
        return out


class BlockTransfer(StencilTransfer):
    """Spreading and interpolation between Lagrangian points and the blocks of a :class:`DistributedStokes`.

    The interface of :class:`fem_poroib.fluid.transfer.Transfer`, with block-shaped grid fields: each rank
    calls :meth:`set_points` with the points it owns (any number, anywhere), :meth:`spread` returns
    its block (d, n_x, n_y, ..) of the force density and :meth:`interpolate` takes its block of u.  All
    three are collective.  The block :meth:`spread` returns is a view of the padded work array,
    valid until the next :meth:`spread` or :meth:`interpolate` (the array is shared, so that a rank
    holds one padded block, not two).  ``timers["exchange"]`` accumulates the time spent routing
    points (the owner's stencil pass that finds each point's block, the sort by destination) and
    moving points, values and ghost layers between ranks.

    The block is padded with w − 1 ghost planes above it along each cut axis (x for slabs; x and y
    for pencils).  Spreading folds the ghosts onto the next rank axis by axis: first the x-ghosts
    over the padded y extent (so the corner travels with them), then the y-ghosts over the local x
    extent; interpolation fills them in the reverse order.  Along an axis that one rank holds whole
    the fold is a local copy (the periodic wrap).
    """

    def __init__(self, grid, stokes, kernel=DEFAULT_KERNEL):
        super().__init__(grid, kernel)
        self.comm = comm = stokes.comm
        d, N = grid.dim, grid.N
        sl = stokes.local_slice
        self.axes = axes = tuple(stokes.cut_axes)
        if any(s.start != 0 or s.stop != N for a, s in enumerate(sl) if a not in axes):
            raise ParameterError("fluid.grid", f"the block transfer needs every axis but {axes} whole", sl)
        self.lo = tuple(int(sl[a].start) for a in axes)
        self.n = tuple(int(sl[a].stop - sl[a].start) for a in axes)
        self.ghost = g = self.kernel.width - 1
        blocks = comm.allgather((self.lo, self.n))
        thin = min(min(n) for _, n in blocks)
        if thin < g:
            raise ParameterError("N", f"every rank's block must be at least {g} planes thick along each cut axis "
                                 f"(the kernel's ghost layer): N = {N} on {comm.size} ranks leaves {thin}; use "
                                 "fewer ranks or the replicated grid", N)
        # the blocks along each cut axis, by their first plane; the rank holding each combination
        starts = [sorted({lo[i] for lo, _ in blocks}) for i in range(len(axes))]
        self._plane_block = []
        for first in starts:
            pb = np.empty(N, dtype=np.int64)
            for b, s in enumerate(first):
                pb[s:] = b
            self._plane_block.append(pb)
        table = np.empty([len(first) for first in starts], dtype=np.int64)
        for r, (lo, _) in enumerate(blocks):
            table[tuple(starts[i].index(lo[i]) for i in range(len(axes)))] = r
        self._table = table
        me = [starts[i].index(self.lo[i]) for i in range(len(axes))]
        self._next, self._prev = [], []
        for i, first in enumerate(starts):
            up, down = list(me), list(me)
            up[i], down[i] = (me[i] + 1) % len(first), (me[i] - 1) % len(first)
            self._next.append(int(table[tuple(up)]))    # holds my ghost planes along axis i
            self._prev.append(int(table[tuple(down)]))  # its ghost planes are my first planes
        extent = [N] * d
        for a, n in zip(axes, self.n):
            extent[a] = n
        self.local_shape = (d,) + tuple(extent)
        self._pad = empty_grid((d,) + tuple(e + (g if a in axes else 0) for a, e in enumerate(extent)))
        self.padded_shape = self._pad.shape  # the block and its ghost planes
        self._own = (slice(None),) + tuple(slice(0, e) for e in extent)
        # along cut axis i: the ghost planes and the first planes, over the local extent of the axes
        # folded before it and the padded extent of those after (so the corners travel once)
        self._faces = []
        for i, a in enumerate(axes):
            index = [slice(None)] * (d + 1)
            for j, b in enumerate(axes[:i]):
                index[1 + b] = slice(0, self.n[j])
            ghosts, firsts = list(index), list(index)
            ghosts[1 + a], firsts[1 + a] = slice(self.n[i], self.n[i] + g), slice(0, g)
            ghosts, firsts = tuple(ghosts), tuple(firsts)
            shape = self._pad[ghosts].shape
            self._faces.append((ghosts, firsts, np.empty(shape), np.empty(shape)))
        self._size = comm.size
        self.timers = {"exchange": 0.0}

    def _alltoallv(self, send, send_counts, recv_counts, d):
        """Rows of ``send`` (grouped by destination, counts per rank) to every rank; the rows received."""
        recv = np.empty((int(recv_counts.sum()), d))
        if self._size == 1:
            recv[:] = send
            return recv
        sc, rc = send_counts * d, recv_counts * d
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
        self.comm.Alltoallv([np.ascontiguousarray(send), (sc, sd), MPI.DOUBLE], [recv, (rc, rd), MPI.DOUBLE])
        return recv

    def set_points(self, X, strict=True):
        """Send this rank's points X (M, d) to their homes and compute their stencils there (collective).

        Returns True if every point of this rank was placed.  A NaN/Inf or absurdly far point is a
        ParameterError on every rank; with ``strict=False`` the rank that has it sends no points
        (its interpolated values are zero) and returns False.
        """
        t0 = time.perf_counter()
        X, ok, base, _ = self._stencil(X)
        d = self.grid.dim
        bad = not ok
        if self._size > 1:
            bad = self.comm.allreduce(bad, op=MPI.LOR)
        if bad and strict:
            self._lost(float(np.abs(X).max()) if not ok else "(on another rank)")
        if not ok:
            home = np.zeros(0, dtype=np.int64)
            self._order = np.zeros(0, dtype=np.int64)
        else:
            home = self._table[tuple(pb[base[:, a]] for pb, a in zip(self._plane_block, self.axes))]
            self._order = np.argsort(home, kind="stable")
        self._send_counts = np.bincount(home, minlength=self._size).astype(np.int64)
        self._recv_counts = np.empty_like(self._send_counts)
        if self._size > 1:
            self.comm.Alltoall(self._send_counts, self._recv_counts)
        else:
            self._recv_counts[:] = self._send_counts
        Xh = self._alltoallv(X[self._order], self._send_counts, self._recv_counts, d)
        t1 = time.perf_counter()
        _, _, base, wts = self._stencil(Xh)  # their owners placed these points
        for a, lo in zip(self.axes, self.lo):
            base[:, a] -= lo  # local plane, in [0, n): the stencil ends in the ghost planes
        self._placed(X.shape[0], base, wts)
        self.timers["exchange"] += t1 - t0
        return ok

    def spread(self, F):
        """This rank's block (d, n_x, n_y, ..) of the force density from the nodal forces F (M, d) of its points."""
        F = self._forces(F)
        d = self.grid.dim
        t0 = time.perf_counter()
        Fh = self._alltoallv(F[self._order], self._send_counts, self._recv_counts, d)
        t1 = time.perf_counter()
        pad = self._pad
        self._spread_loop(Fh, self._base, self._wts, self._scale, pad)
        t2 = time.perf_counter()
        for i, (ghosts, firsts, sent, into) in enumerate(self._faces):
            if self._next[i] == self.comm.rank:
                pad[firsts] += pad[ghosts]
            else:
                sent[:] = pad[ghosts]
                self.comm.Sendrecv(sent, dest=self._next[i], sendtag=11, recvbuf=into, source=self._prev[i],
                                   recvtag=11)
                pad[firsts] += into
        self.timers["exchange"] += (t1 - t0) + (time.perf_counter() - t2)
        return pad[self._own]

    def interpolate(self, u, out=None):
        """Values U (M, d) at this rank's points of the field whose block ``u`` (d, n_x, n_y, ..) this rank holds."""
        if not self._ready:
            self._no_points()
        d = self.grid.dim
        u = np.asarray(u, dtype=np.float64)
        if u.shape != self.local_shape:
            raise ParameterError("u", f"must be this rank's block, shape {self.local_shape}", u.shape)
        t0 = time.perf_counter()
        pad = self._pad
        pad[self._own] = u
        for i in reversed(range(len(self.axes))):
            ghosts, firsts, sent, into = self._faces[i]
            if self._next[i] == self.comm.rank:
                pad[ghosts] = pad[firsts]
            else:
                sent[:] = pad[firsts]
                self.comm.Sendrecv(sent, dest=self._prev[i], sendtag=12, recvbuf=into, source=self._next[i],
                                   recvtag=12)
                pad[ghosts] = into
        t1 = time.perf_counter()
        Uh = np.empty((self._base.shape[0], d))
        self._interp_loop(pad, self._base, self._wts, Uh)
        t2 = time.perf_counter()
        back = self._alltoallv(Uh, self._recv_counts, self._send_counts, d)
        out = np.empty((self._M, d)) if out is None else self._checked_out(out, (self._M, d))
        out[:] = 0.0  # the points of a rank that lost them were not sent: their values are zero
        out[self._order] = back
        self.timers["exchange"] += (t1 - t0) + (time.perf_counter() - t2)
        return out
