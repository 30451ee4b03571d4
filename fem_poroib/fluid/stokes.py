"""Periodic Eulerian grid and the Fourier-spectral Stokes solver.

After the rearrangement of Sec. 2.4 of Strychalski, Copos, Lewis & Guy,
J. Comput. Phys. 282 (2015), the fluid velocity solves the forced Stokes
equations with the spread elastic force density (eqs. 37-38, 14),

    mu Lap u - grad p + f = 0,      f = S F_elastic^net,                  (38)
    div u = 0,                                                            (14)

on the periodic box [0, L)^d, d = 2 or 3, discretised on N^d nodes
x_i = i h, h = L / N (node-centred; the same nodes the transfer operators use).

With the Fourier coefficients hat(.) of the discrete Fourier transform and the
wave vectors k = 2 pi m / L, m_d in {-N/2, ..., N/2 - 1}, the solution is

    hat u(k) = (I - k k^T / |k|^2) hat f(k) / (mu |k|^2),
    hat p(k) = -i k . hat f(k) / |k|^2.

Two modes are set to zero:

* k = 0: the mean of u and p is zero.  A non-zero mean force cannot be
  balanced in a periodic box (there is no steady Stokes flow for it); the mean
  of f is simply dropped.  The net elastic force of the poroelastic network is
  zero anyway, so for the spread network force this loses nothing but rounding.
* the Nyquist modes (m_d = -N/2 along any axis) of u and p: their partner +N/2
  is not represented, so keeping them would make the discrete operator
  non-symmetric (and complex for the gradient part).  With them zeroed the
  discrete solution operator f -> u is real, symmetric and positive
  semi-definite on the grid.

The multipliers (the d(d+1)/2 distinct entries of the projected inverse
Laplacian and the d entries of the pressure multiplier, all real) are computed
once in :class:`StokesFFT`; one solve costs one batched forward real FFT of
the d force components, one compiled multiply, one batched inverse real FFT
(and one more inverse FFT only if the pressure is requested).

Two FFT backends compute the same transforms (the results agree to rounding):

* ``"fftw"`` (preferred, used by ``backend="auto"`` when ``import pyfftw``
  works): ``pyfftw.FFTW`` plans made once per solver on SIMD-aligned buffers
  (one thread unless ``workers`` says otherwise), planned with FFTW_MEASURE
  (FFTW_ESTIMATE for grids of more than 2^20 nodes, where measuring would take
  seconds; at most 2 s of planning per plan), executed with ``execute()`` and
  no normalisation: the 1/N^d of the inverse transform is folded into the
  multipliers.  The pressure gets its own inverse plan, made on the first
  request;
* ``"scipy"``: ``scipy.fft.rfftn`` / ``irfftn`` (the fallback: pyfftw is
  optional, and Debian 13 does not ship it).
"""

import os
import pickle
from dataclasses import dataclass

import numba
import numpy as np
import scipy.fft as sfft

from ..errors import ParameterError, check, is_integer
from ..io.files import cache_dir, save_bytes_atomic

__all__ = ["PeriodicGrid", "StokesFFT", "BACKENDS", "fftw_available"]

BACKENDS = ("auto", "fftw", "scipy")

# FFTW_MEASURE plans (a few 0.1 s) up to this many grid nodes, FFTW_ESTIMATE (milliseconds) above
_MEASURE_MAX_NODES = 2 ** 20
_PLAN_TIME_LIMIT = 2.0                            # seconds per plan: a safety net for slow machines
_ALIGN = 64                                       # bytes; >= pyfftw.simd_alignment (16, 32 or 64)

_pyfftw = None                                    # the module, False if it cannot be imported


_wisdom_loaded = False


def _wisdom_path():
    return os.path.join(cache_dir("fftw"), "wisdom.pickle")


def _with_wisdom(make_plans, comm=None):
    """Make FFTW plans with the machine's cached wisdom, and cache what planning learnt.

    With the same wisdom FFTW makes the same plans, so runs on a machine repeat each other to the
    last bit once the wisdom for a grid is cached; without it, FFTW_MEASURE may choose differently
    from run to run and results differ at rounding level.  With a communicator, rank 0 plans
    first and hands its wisdom to the others, so every rank makes the same plans, and only
    rank 0 writes the cache (collective).
    """
    global _wisdom_loaded
    fftw = _load_pyfftw()
    root = comm is None or comm.rank == 0
    path = _wisdom_path()
    if root and not _wisdom_loaded:
        _wisdom_loaded = True
        try:
            with open(path, "rb") as fh:
                fftw.import_wisdom(pickle.load(fh))
        except (OSError, pickle.UnpicklingError, EOFError, ValueError, TypeError):
            pass  # no or unusable wisdom: plan afresh
    before = fftw.export_wisdom()
    plans = make_plans() if root else None
    if comm is not None and comm.size > 1:
        wisdom = comm.bcast(fftw.export_wisdom() if root else None, root=0)
        if not root:
            fftw.import_wisdom(wisdom)
            plans = make_plans()
    after = fftw.export_wisdom()
    if root and after != before:
        try:
            save_bytes_atomic(path, pickle.dumps(after))
        except OSError:
            pass  # a read-only cache costs only planning time
    return plans


def _load_pyfftw():
    global _pyfftw
    if _pyfftw is None:
        try:
            import pyfftw  # optional (Debian 13 does not ship it): imported on the first use
            pyfftw.FFTW                           # noqa: B018 - a broken install fails here
            _pyfftw = pyfftw
        except Exception:                         # ImportError, or a pyfftw without its FFTW library
            _pyfftw = False
    return _pyfftw or None


def fftw_available():
    """True if the ``"fftw"`` backend of :class:`StokesFFT` can be used (pyfftw imports)."""
    return _load_pyfftw() is not None


def _aligned_empty(shape, dtype=np.float64, align=_ALIGN):
    """An uninitialised C-contiguous array whose data start at a multiple of ``align`` bytes."""
    dtype = np.dtype(dtype)
    n = 1
    for m in shape:
        n *= int(m)
    buf = np.empty(n * dtype.itemsize + align, dtype=np.uint8)
    off = -buf.__array_interface__["data"][0] % align
    return buf[off:off + n * dtype.itemsize].view(dtype).reshape(shape)


@numba.njit(cache=True)
def _nrt_empty(shape):
    # numba allocates arrays 32-byte aligned (its preferred alignment), 4x faster than _aligned_empty
    return np.empty(shape, dtype=np.float64)


def empty_grid(shape):
    """An uninitialised float64 grid array, 32-byte aligned if possible (cheaply): a valid FFTW input/output."""
    return _nrt_empty(tuple(shape))


@dataclass(frozen=True)
class PeriodicGrid:
    """N^dim periodic nodes x_i = i h, h = L / N, i = 0 .. N-1 along each axis.

    Grid arrays are indexed ``f[c, i, j]`` (2-D) / ``f[c, i, j, k]`` (3-D):
    component first, then the index along x, y, (z).
    """

    N: int
    dim: int = 2
    L: float = 1.0

    def __post_init__(self):
        check(is_integer(self.N) and self.N >= 8 and self.N % 2 == 0,
              "N", "must be an even integer >= 8", self.N)
        check(is_integer(self.dim) and self.dim in (2, 3), "dim", "must be 2 or 3", self.dim)
        ok = isinstance(self.L, (int, float, np.integer, np.floating)) and not isinstance(self.L, bool)
        check(ok and np.isfinite(self.L) and self.L > 0, "L", "box length must be a finite number > 0", self.L)
        object.__setattr__(self, "N", int(self.N))
        object.__setattr__(self, "dim", int(self.dim))
        object.__setattr__(self, "L", float(self.L))

    @property
    def h(self):
        """Grid spacing L / N."""
        return self.L / self.N

    @property
    def shape(self):
        """(N,) * dim: the shape of one scalar grid field."""
        return (self.N,) * self.dim

    @property
    def vector_shape(self):
        """(dim, N, ..., N): the shape of a vector grid field."""
        return (self.dim,) + self.shape

    def coordinates(self, mesh=False):
        """Node coordinates: a list of dim 1-D arrays i h, or with ``mesh=True`` their ij meshgrid."""
        axes = [np.arange(self.N, dtype=np.float64) * self.h for _ in range(self.dim)]
        if mesh:
            return np.meshgrid(*axes, indexing="ij")
        return axes

    def wavenumbers(self):
        """The 1-D wavenumbers 2 pi m / L, m = fftfreq order (full axis) and rfftfreq (last axis)."""
        full = 2.0 * np.pi * np.fft.fftfreq(self.N, d=1.0 / self.N) / self.L
        half = 2.0 * np.pi * np.arange(self.N // 2 + 1, dtype=np.float64) / self.L
        return full, half


# --- compiled spectral multiply -------------------------------------------------------------------
# The rfftn output (d, N, .., N/2+1) complex is viewed as fr (d, n, 2) float64 (n modes, re/im):
# a flat loop over real numbers vectorises (about 3x faster than a loop over complex entries).
# P (d(d+1)/2, n) holds the upper triangle of (I - k k^T/|k|^2)/(mu |k|^2), Q (d, n) k/|k|^2;
# hat p = -i sum_b Q_b hat f_b.  _mult2 and _mult3 read alike and are kept apart on purpose: the
# symmetric 2x2 and 3x3 products written out, against one loop over d and the matrix entries,
# measured 45 against 862 µs (2-D, 256 x 129 modes) and 626 against 6860 µs (3-D, 64² x 33).


@numba.njit(cache=True)
def _mult2(fr, P):
    n = fr.shape[1]
    for i in range(n):
        a = P[0, i]
        b = P[1, i]
        c = P[2, i]
        x0 = fr[0, i, 0]
        y0 = fr[0, i, 1]
        x1 = fr[1, i, 0]
        y1 = fr[1, i, 1]
        fr[0, i, 0] = a * x0 + b * x1
        fr[0, i, 1] = a * y0 + b * y1
        fr[1, i, 0] = b * x0 + c * x1
        fr[1, i, 1] = b * y0 + c * y1


@numba.njit(cache=True)
def _pressure(fr, Q, pr):
    """p̂ = −i k·f̂/|k|² (Q = k/|k|², already scaled) from the spectrum before _mult2/_mult3 project it."""
    d = fr.shape[0]
    n = fr.shape[1]
    for i in range(n):
        re = 0.0
        im = 0.0
        for a in range(d):
            re += Q[a, i] * fr[a, i, 1]
            im -= Q[a, i] * fr[a, i, 0]
        pr[i, 0] = re
        pr[i, 1] = im


@numba.njit(cache=True)
def _mult3(fr, P):
    # P rows: [P00, P01, P02, P11, P12, P22]
    n = fr.shape[1]
    for i in range(n):
        p00 = P[0, i]
        p01 = P[1, i]
        p02 = P[2, i]
        p11 = P[3, i]
        p12 = P[4, i]
        p22 = P[5, i]
        for r in range(2):
            f0 = fr[0, i, r]
            f1 = fr[1, i, r]
            f2 = fr[2, i, r]
            fr[0, i, r] = p00 * f0 + p01 * f1 + p02 * f2
            fr[1, i, r] = p01 * f0 + p11 * f1 + p12 * f2
            fr[2, i, r] = p02 * f0 + p12 * f1 + p22 * f2


class StokesFFT:
    """Fourier-spectral solver of mu Lap u - grad p + f = 0, div u = 0 on a :class:`PeriodicGrid`.

    ``backend``: ``"auto"`` (``"fftw"`` if pyfftw can be imported, else ``"scipy"``), ``"fftw"``
    or ``"scipy"``; the one in use is :attr:`backend` (and, for fftw, the planner flag
    :attr:`planner`).  ``workers``: the number of FFT threads (None: one; negative: as in
    scipy.fft, ``os.cpu_count() + 1 + workers``), passed to ``scipy.fft`` or to the FFTW plans.
    """

    def __init__(self, grid, mu, workers=None, backend="auto", comm=None):
        if not isinstance(grid, PeriodicGrid):
            raise ParameterError("grid", "must be a PeriodicGrid", type(grid).__name__)
        ok = isinstance(mu, (int, float, np.integer, np.floating)) and not isinstance(mu, bool)
        check(ok and np.isfinite(mu) and mu > 0, "mu", "fluid viscosity must be > 0", mu)
        check(workers is None or (is_integer(workers) and workers != 0), "workers",
              "must be None or a non-zero integer", workers)
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise ParameterError("backend", "must be one of " + ", ".join(repr(b) for b in BACKENDS), backend)
        if backend != "scipy":
            fftw = _load_pyfftw()
            if fftw is None and backend == "fftw":
                raise ParameterError("backend", "pyfftw is not installed; use 'scipy'", backend)
            backend = "scipy" if fftw is None else "fftw"
        self.grid = grid
        self.comm = comm  # ranks that solve the same problem (the replicated grid): they share FFTW plans
        self.mu = float(mu)
        self.workers = workers
        self.backend = backend
        self.planner = None
        d, N = grid.dim, grid.N
        self._axes = tuple(range(1, d + 1))
        self._s = grid.shape
        full, half = grid.wavenumbers()
        # m = -N/2 sits at index N/2 of a full axis and at index N/2 (the last) of the half axis
        ks = [full] * (d - 1) + [half]
        K = np.meshgrid(*ks, indexing="ij")
        k2 = sum(k * k for k in K)
        keep = np.ones(k2.shape, dtype=bool)
        for a in range(d):
            sl = [slice(None)] * d
            sl[a] = N // 2
            keep[tuple(sl)] = False
        keep.flat[0] = False                      # k = 0
        inv_k2 = np.zeros_like(k2)
        inv_k2[keep] = 1.0 / k2[keep]
        pairs = [(a, b) for a in range(d) for b in range(a, d)]
        P = np.empty((len(pairs),) + k2.shape)
        for n, (a, b) in enumerate(pairs):
            P[n] = ((1.0 if a == b else 0.0) - K[a] * K[b] * inv_k2) * inv_k2 / self.mu
            P[n][~keep] = 0.0
        Q = np.empty((d,) + k2.shape)
        for a in range(d):
            Q[a] = K[a] * inv_k2
        if backend == "fftw":
            # FFTW's inverse transform is unnormalised (execute() applies no normalise_idft):
            # the 1/N^d of irfftn is folded into the multipliers (a rounding-level difference from scipy's normalisation)
            P /= float(N) ** d
            Q /= float(N) ** d
        self._hshape = k2.shape                   # (N, .., N/2 + 1)
        self._P = np.ascontiguousarray(P.reshape(len(pairs), -1))
        self._Q = np.ascontiguousarray(Q.reshape(d, -1))
        self._mult = _mult2 if d == 2 else _mult3
        if backend == "fftw":
            self._init_fftw()

    # --- FFTW plans ---------------------------------------------------------------------------

    def _threads(self):
        w = self.workers
        if w is None:
            return 1
        if w < 0:
            return max(1, (os.cpu_count() or 1) + 1 + w)
        return int(w)

    def _init_fftw(self):
        fftw = _load_pyfftw()
        g = self.grid
        d = g.dim
        self.planner = "FFTW_MEASURE" if g.N ** d <= _MEASURE_MAX_NODES else "FFTW_ESTIMATE"
        self._nthreads = self._threads()
        # buffers: real input, half-spectrum, real output (all aligned, C-contiguous)
        self._fin = _aligned_empty(g.vector_shape)
        self._fh = _aligned_empty((d,) + self._hshape, np.complex128)
        self._fout = _aligned_empty(g.vector_shape)
        kw = {"threads": self._nthreads, "planning_timelimit": _PLAN_TIME_LIMIT}
        self._fwd, self._inv = _with_wisdom(comm=self.comm, make_plans=lambda: (
            fftw.FFTW(self._fin, self._fh, axes=self._axes, direction="FFTW_FORWARD", flags=(self.planner,), **kw),
            fftw.FFTW(self._fh, self._fout, axes=self._axes, direction="FFTW_BACKWARD",
                      flags=(self.planner, "FFTW_DESTROY_INPUT"), **kw)))
        self._fr = self._fh.reshape(d, -1).view(np.float64).reshape(d, -1, 2)
        self._fwd_in = self._fin                  # the arrays the plans currently point at
        self._inv_out = self._fout
        self._align_in = self._fwd.input_alignment
        self._align_out = self._inv.output_alignment
        self._pinv = None                         # the pressure plan, made on the first request
        self._is_aligned = fftw.is_byte_aligned

    def _init_pressure_plan(self):
        fftw = _load_pyfftw()
        g = self.grid
        self._ph = _aligned_empty(self._hshape, np.complex128)
        self._pout = _aligned_empty(g.shape)
        self._pinv = _with_wisdom(comm=self.comm, make_plans=lambda: fftw.FFTW(
            self._ph, self._pout, axes=tuple(range(g.dim)), direction="FFTW_BACKWARD",
            flags=(self.planner, "FFTW_DESTROY_INPUT"), threads=self._nthreads, planning_timelimit=_PLAN_TIME_LIMIT))
        self._pr = self._ph.reshape(-1).view(np.float64).reshape(-1, 2)
        self._palign = self._pinv.output_alignment

    def _usable(self, a, align):
        """a can be handed to a plan as is: a C-contiguous float64 ndarray aligned to ``align`` bytes."""
        return (type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous
                and self._is_aligned(a, align))

    def _solve_fftw(self, f, pressure, out):
        # The plans are pointed (update_arrays, no copy) at the caller's f and at the array that
        # receives u whenever these are aligned; otherwise the solver's own buffers are used and
        # copied.  r2c transforms leave their input intact; the c2r ones only overwrite the
        # solver's own half-spectrum buffers.  A plan keeps a reference to the last arrays it
        # was pointed at (so ``is`` identifies them reliably); it never writes to an input.
        g = self.grid
        if self._usable(f, self._align_in):
            src = f
        else:
            np.copyto(self._fin, f)
            src = self._fin
        if src is not self._fwd_in:
            self._fwd.update_arrays(src, self._fh)
            self._fwd_in = src
        self._fwd.execute()
        if pressure:
            if self._pinv is None:
                self._init_pressure_plan()
            _pressure(self._fr, self._Q, self._pr)
        self._mult(self._fr, self._P)
        if out is None:
            u = _nrt_empty(g.vector_shape)
            if not self._is_aligned(u, self._align_out):
                u = _aligned_empty(g.vector_shape)
        elif self._usable(out, self._align_out):
            u = out
        else:
            u = self._fout
        if u is not self._inv_out:
            self._inv.update_arrays(self._fh, u)
            self._inv_out = u
        self._inv.execute()
        if out is not None and u is not out:
            out[...] = u
            u = out
        if not pressure:
            return u
        p = _nrt_empty(g.shape)
        if not self._is_aligned(p, self._palign):
            p = _aligned_empty(g.shape)
        self._pinv.update_arrays(self._ph, p)
        self._pinv.execute()
        return u, p

    # --- solve --------------------------------------------------------------------------------

    def solve(self, f, pressure=False, out=None):
        """Velocity u (d, N, .., N) for the force density f (d, N, .., N); with ``pressure=True`` (u, p).

        With a communicator and FFTW, the first ``pressure=True`` call makes the pressure plan on
        every rank: make it on all ranks together.

        ``out`` (optional, float64 of the shape of f) receives u.  The mean and
        the Nyquist modes of u and p are zero (see the module docstring).  f is not modified.
        """
        g = self.grid
        f = np.asarray(f, dtype=np.float64)
        if f.shape != g.vector_shape:
            raise ParameterError("f", f"must have shape {g.vector_shape}", f.shape)
        if out is not None and (not isinstance(out, np.ndarray) or out.shape != g.vector_shape
                                or out.dtype != np.float64):
            raise ParameterError("out", f"must be a float64 array of shape {g.vector_shape}",
                                 getattr(out, "shape", out))
        if self.backend == "fftw":
            return self._solve_fftw(f, pressure, out)
        d = g.dim
        fh = np.ascontiguousarray(sfft.rfftn(f, axes=self._axes, workers=self.workers))
        fr = fh.reshape(d, -1).view(np.float64).reshape(d, -1, 2)
        if pressure:
            ph = np.empty(self._hshape, dtype=np.complex128)
            _pressure(fr, self._Q, ph.reshape(-1).view(np.float64).reshape(-1, 2))
        self._mult(fr, self._P)
        u = sfft.irfftn(fh, s=self._s, axes=self._axes, overwrite_x=True, workers=self.workers)
        if out is not None:
            out[...] = u
            u = out
        if not pressure:
            return u
        p = sfft.irfftn(ph, s=self._s, overwrite_x=True, workers=self.workers)
        return u, p
