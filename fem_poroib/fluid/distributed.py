"""Distributed-memory grids: each rank holds one x-slab of the periodic grid (mpi4py-fft).

:class:`DistributedStokes` is the Stokes solver.  The replicated solver
(:class:`fem_poroib.fluid.StokesFFT`) gives every rank the whole grid; here the grid is cut
into slabs along x (``PFFT`` with a one-dimensional processor grid), each rank transforms its
slab and the transposes are mpi4py-fft's.  The spectral operator is the replicated solver's,
applied to the local block of wavenumbers:

    û = (I − k kᵀ/|k|²) f̂ / (μ |k|²),   p̂ = −i k·f̂/|k|²,   û(0) = 0, Nyquist modes dropped,

so both solvers give the same velocity to rounding (tested under ``mpirun -n 2``).

:class:`SlabTransfer` is spreading (eq. 10) and interpolation (eq. 11) onto these slabs.  A
Lagrangian point's stencil covers the x-planes base .. base + w − 1 (w the kernel's width; base
as in :mod:`fem_poroib.fluid.transfer`); the rank whose slab holds ``base`` is the point's *home*.
At each :meth:`SlabTransfer.set_points` every rank sends the points it owns (the network's
dolfinx partition, which knows nothing of slabs) to their homes (one ``Alltoallv`` of the
positions); a home spreads into its slab padded with w − 1 ghost planes above it and sends the
ghost planes to the next rank, which adds them to its first planes (periodic: the last rank's
go to rank 0).  Interpolation is the reverse: a rank receives the next rank's first w − 1
planes of u into its ghost planes, interpolates at the points it is home to and returns each
value to the point's owner.  So only ghost layers and the points a rank does not own near its
slab travel; no rank ever holds more of the grid than its slab and w − 1 planes.  What it shares
with the replicated transfer (the checks, the stencil pass into reused buffers, the compiled
loops, which read the padded slab's shape) is :class:`fem_poroib.fluid.transfer.StencilTransfer`.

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

__all__ = ["DistributedStokes", "SlabTransfer", "available"]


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


class DistributedStokes:
    """μ Δu − ∇p + f = 0, ∇·u = 0 on a :class:`~fem_poroib.fluid.PeriodicGrid`, the grid in x-slabs.

    ``solve(f)`` takes this rank's slab of the force density, shape ``(d,) + local_shape``, and
    returns the slab of the velocity; ``local_slice`` says which part of the global grid it is,
    ``scatter``/``gather`` convert to and from a global array (for tests and output).
    """

    def __init__(self, grid, mu, comm):
        if not available():
            raise ParameterError("grid", "the distributed grid needs mpi4py-fft (Debian: python3-mpi4py-fft); "
                                 "use the replicated grid", "distributed")
        from mpi4py_fft import PFFT, newDistArray  # optional: imported only for a distributed grid

        check(np.isfinite(mu) and mu > 0, "mu", "fluid viscosity must be > 0", mu)
        self.grid, self.mu, self.comm = grid, float(mu), comm
        d, N = grid.dim, grid.N
        # collapse: the axes a slab holds whole are one multi-dimensional FFTW plan, not one plan per
        # axis with copies between (3x faster at 128³: 21 against 66 ms per forward + inverse pair)
        self.fft = PFFT(comm, grid.shape, axes=tuple(range(d)), dtype=np.float64, grid=(-1,) + (1,) * (d - 1),
                        collapse=True)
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
        """This rank's slab of u for its slab of f, with ``pressure=True`` (u, p) (collective)."""
        d = self.grid.dim
        f = np.asarray(f, dtype=np.float64)
        if f.shape != (d,) + self.local_shape:
            raise ParameterError("f", f"must be this rank's slab, shape {(d,) + self.local_shape}", f.shape)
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
        """This rank's slab of a global (d, N, .., N) array."""
        return np.ascontiguousarray(f_global[(slice(None),) + tuple(self.local_slice)])

    def gather(self, u_local, root=0):
        """The global array from every rank's slab, on ``root`` (None elsewhere; collective)."""
        pieces = self.comm.gather((tuple((s.start, s.stop) for s in self.local_slice), u_local), root=root)
        if self.comm.rank != root:
            return None
        out = np.empty((self.grid.dim,) + self.grid.shape)
        for bounds, piece in pieces:
            out[(slice(None),) + tuple(slice(a, b) for a, b in bounds)] = piece
        return out


class SlabTransfer(StencilTransfer):
    """Spreading and interpolation between Lagrangian points and the slabs of a :class:`DistributedStokes`.

    The interface of :class:`fem_poroib.fluid.transfer.Transfer`, with slab-shaped grid fields: each rank
    calls :meth:`set_points` with the points it owns (any number, anywhere), :meth:`spread` returns
    its slab (d, n_x, N, ..) of the force density and :meth:`interpolate` takes its slab of u.  All
    three are collective.  The slab :meth:`spread` returns is a view of the padded work array,
    valid until the next :meth:`spread` or :meth:`interpolate` (the array is shared, so that a rank
    holds one padded slab, not two).  ``timers["exchange"]`` accumulates the time spent routing
    points (the owner's stencil pass that finds each point's slab, the sort by destination) and
    moving points, values and ghost planes between ranks.
    """

    def __init__(self, grid, stokes, kernel=DEFAULT_KERNEL):
        super().__init__(grid, kernel)
        self.comm = comm = stokes.comm
        d, N = grid.dim, grid.N
        sl = stokes.local_slice
        if any(s.start != 0 or s.stop != N for s in sl[1:]):
            raise ParameterError("fluid.grid", "the slab transfer needs x-slabs (every other axis whole)", sl)
        self.lo, self.n = int(sl[0].start), int(sl[0].stop - sl[0].start)
        self.ghost = g = self.kernel.width - 1
        slabs = comm.allgather((self.lo, self.n))
        if min(n for _, n in slabs) < g:
            raise ParameterError("N", f"every rank's slab must be at least {g} x-planes thick (the kernel's ghost "
                                 f"layer): N = {N} on {comm.size} ranks leaves {min(n for _, n in slabs)}; use "
                                 "fewer ranks or the replicated grid", N)
        owner = np.empty(N, dtype=np.int64)
        for r, (lo, n) in enumerate(slabs):
            owner[lo:lo + n] = r
        self._owner = owner
        self._next = int(owner[(self.lo + self.n) % N])  # holds my ghost planes
        self._prev = int(owner[(self.lo - 1) % N])       # its ghost planes are my first planes
        self.local_shape = (d, self.n) + grid.shape[1:]
        self._pad = empty_grid((d, self.n + g) + grid.shape[1:])
        self._halo = np.empty((d, g) + grid.shape[1:])
        self._halo_in = np.empty_like(self._halo)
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
            home = self._owner[base[:, 0]]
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
        base[:, 0] -= self.lo  # local x-plane, in [0, n): the stencil ends in the ghost planes
        self._placed(X.shape[0], base, wts)
        self.timers["exchange"] += t1 - t0
        return ok

    def spread(self, F):
        """This rank's slab (d, n_x, N, ..) of the force density from the nodal forces F (M, d) of its points."""
        F = self._forces(F)
        d, g, n = self.grid.dim, self.ghost, self.n
        t0 = time.perf_counter()
        Fh = self._alltoallv(F[self._order], self._send_counts, self._recv_counts, d)
        t1 = time.perf_counter()
        pad = self._pad
        self._spread_loop(Fh, self._base, self._wts, self._scale, pad)
        t2 = time.perf_counter()
        if self._size == 1:
            pad[:, :g] += pad[:, n:n + g]
        else:
            self._halo[:] = pad[:, n:n + g]
            self.comm.Sendrecv(self._halo, dest=self._next, sendtag=11, recvbuf=self._halo_in,
                               source=self._prev, recvtag=11)
            pad[:, :g] += self._halo_in
        self.timers["exchange"] += (t1 - t0) + (time.perf_counter() - t2)
        return pad[:, :n]

    def interpolate(self, u, out=None):
        """Values U (M, d) at this rank's points of the field whose slab ``u`` (d, n_x, N, ..) this rank holds."""
        if not self._ready:
            self._no_points()
        d, g, n = self.grid.dim, self.ghost, self.n
        u = np.asarray(u, dtype=np.float64)
        if u.shape != self.local_shape:
            raise ParameterError("u", f"must be this rank's slab, shape {self.local_shape}", u.shape)
        t0 = time.perf_counter()
        pad = self._pad
        pad[:, :n] = u
        if self._size == 1:
            pad[:, n:n + g] = u[:, :g]
        else:
            self._halo[:] = u[:, :g]
            self.comm.Sendrecv(self._halo, dest=self._prev, sendtag=12, recvbuf=self._halo_in,
                               source=self._next, recvtag=12)
            pad[:, n:n + g] = self._halo_in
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
