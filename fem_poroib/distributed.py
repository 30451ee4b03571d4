"""A distributed-memory Stokes solver: each rank holds one slab of the periodic grid (mpi4py-fft).

The replicated solver (:class:`fem_poroib.fluid.StokesFFT`) gives every rank the whole grid;
here the grid is cut into slabs along x (``PFFT`` with a one-dimensional processor grid), each
rank transforms its slab and the transposes are mpi4py-fft's.  The spectral operator is the
replicated solver's, applied to the local block of wavenumbers:

    û = (I − k kᵀ/|k|²) f̂ / (μ |k|²),   û(0) = 0, Nyquist modes dropped,

so both solvers give the same velocity to rounding (tested under ``mpirun -n 2``).

This is the solver only: the immersed system still spreads onto and interpolates from a
replicated grid (spreading into slabs with ghost layers and migrating the Lagrangian points
near each slab are not written yet).  ``python3 -m mpi4py_fft`` is Debian's python3-mpi4py-fft.
"""

import numpy as np

from .errors import ParameterError, check

__all__ = ["DistributedStokes", "available"]


def available():
    try:
        import mpi4py_fft  # noqa: F401
    except ImportError:
        return False
    return True


class DistributedStokes:
    """μ Δu − ∇p + f = 0, ∇·u = 0 on a :class:`~fem_poroib.fluid.PeriodicGrid`, the grid in x-slabs.

    ``solve(f)`` takes this rank's slab of the force density, shape ``(d,) + local_shape``, and
    returns the slab of the velocity; ``local_slice`` says which part of the global grid it is,
    ``scatter``/``gather`` convert to and from a global array (for tests and output).
    """

    def __init__(self, grid, mu, comm):
        if not available():
            raise ParameterError("fft", "the distributed solver needs mpi4py-fft (Debian: python3-mpi4py-fft)",
                                 "distributed")
        from mpi4py_fft import PFFT, newDistArray

        check(np.isfinite(mu) and mu > 0, "mu", "fluid viscosity must be > 0", mu)
        self.grid, self.mu, self.comm = grid, float(mu), comm
        d, N = grid.dim, grid.N
        self.fft = PFFT(comm, grid.shape, axes=tuple(range(d)), dtype=np.float64, grid=(-1,) + (1,) * (d - 1))
        self.local_slice = self.fft.local_slice(False)
        spectral = self.fft.local_slice(True)
        self.local_shape = tuple(s.stop - s.start for s in self.local_slice)
        self._f = newDistArray(self.fft, False)
        self._fh = [newDistArray(self.fft, True) for _ in range(d)]
        full, half = grid.wavenumbers()
        axes = [full] * (d - 1) + [half]
        index = [np.arange(len(a))[s] for a, s in zip(axes, spectral)]
        K = np.meshgrid(*[a[s] for a, s in zip(axes, spectral)], indexing="ij")
        k2 = sum(k * k for k in K)
        keep = np.ones(k2.shape, dtype=bool)
        for a in range(d):  # the Nyquist planes, as the replicated solver drops them
            shape = [1] * d
            shape[a] = -1
            keep &= (index[a] != N // 2).reshape(shape)
        zero = np.ones(k2.shape, dtype=bool)
        for a in range(d):
            shape = [1] * d
            shape[a] = -1
            zero &= (index[a] == 0).reshape(shape)
        keep &= ~zero
        inv_k2 = np.zeros_like(k2)
        inv_k2[keep] = 1.0 / k2[keep]
        self._K, self._inv_k2, self._keep = K, inv_k2, keep

    def solve(self, f):
        """This rank's slab of u for its slab of f (collective)."""
        d = self.grid.dim
        f = np.asarray(f, dtype=np.float64)
        if f.shape != (d,) + self.local_shape:
            raise ParameterError("f", f"must be this rank's slab, shape {(d,) + self.local_shape}", f.shape)
        for c in range(d):
            self._f[:] = f[c]
            self.fft.forward(self._f, self._fh[c])  # normalised: backward is the plain inverse
        div = sum(self._K[c] * self._fh[c] for c in range(d)) * self._inv_k2
        u = np.empty_like(f)
        for c in range(d):
            uh = (self._fh[c] - self._K[c] * div) * (self._inv_k2 / self.mu)
            uh[~self._keep] = 0.0
            self.fft.backward(uh, self._f)
            u[c] = self._f
        return u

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
