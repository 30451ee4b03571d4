r"""Reference solutions for the relaxing poroelastic disk (2-D) and ball (3-D).

This is the validation problem of Strychalski, Copos, Lewis & Guy,
J. Comput. Phys. 282 (2015), Section 3.  A disk (``dim=2``) or ball
(``dim=3``) of radius ``R`` of a linearly elastic network, eq. (41),

    σ_e = 2 μ_E E + λ_E tr(E) I,     E = (∇q + ∇qᵀ)/2,

moving with drag ξ through a fluid at rest, is stretched radially and let go.
With q(r, t) the radial component of the displacement, eqs. (40)-(42) give
eq. (43) (written for the disk in the paper; ``d`` is the dimension)

    ξ q_t = K ( q_rr + (d-1) q_r / r − (d-1) q / r² ),    K = 2 μ_E + λ_E,

with q(0, t) = 0 by symmetry and the no-stress condition at r = R, eq. (44),

    K q_r + (d-1) λ_E q / r = 0     (disk: K q_r + λ_E q / r = 0),

from the initial state eq. (45), q(r, 0) = a r (paper: a = 1e-4, R = 0.3,
μ_E = λ_E = 0.05, ξ = 1, so the largest displacement is q_max = a R = 3e-5).
The radial operator is  L q = ∂_r( r^{1-d} ∂_r( r^{d-1} q ) ).

Two references are provided:

* :class:`RadialFD` — the paper's refined 1-D solution: cell-centred finite
  differences (second order) in space, backward Euler in time, Δr = R/500,
  Δt = 1e-5;
* :class:`RadialExact` — the separation-of-variables series: modes J1(α_n r)
  (disk) or j1(α_n r) (ball), decay rates K α_n² / ξ; the slowest decay time
  1/(K α_1²/ξ) is the paper's "characteristic timescale ≈ 0.14".

and two helpers for the 2-D/3-D immersed-boundary demos:
:func:`radial_displacement_field` (q(r,t) (s − c)/r at Lagrangian reference
points) and :func:`normalized_errors` (the L2/L∞ error norms of Figs. 4-5,
normalised by q_max).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import special
from scipy.linalg import lapack
from scipy.optimize import brentq

from mpi4py import MPI

from .errors import check, is_integer, is_real  # check raises a ParameterError naming the parameter

__all__ = [
    "RadialProblem",
    "RadialFD",
    "RadialExact",
    "radial_displacement_field",
    "normalized_errors",
]

# Radii up to this fraction beyond R are accepted (points projected onto the
# boundary by a mesher carry rounding); they are evaluated by extrapolation.
_R_TOLERANCE = 1e-2




@dataclass(frozen=True)
class RadialProblem:
    """Parameters of the relaxing disk/ball, eqs. (43)-(45).

    ``R`` radius, ``mu_E`` and ``lambda_E`` Lamé coefficients of the network,
    ``xi`` drag coefficient, ``a`` initial radial strain (q(r,0) = a r),
    ``dim`` 2 (disk) or 3 (ball).  Defaults are the paper's Section 3 values.
    """

    R: float = 0.3
    mu_E: float = 0.05
    lambda_E: float = 0.05
    xi: float = 1.0
    a: float = 1e-4
    dim: int = 2

    def __post_init__(self):
        for name in ("R", "mu_E", "xi", "a"):
            v = getattr(self, name)
            check(is_real(v) and v > 0, name, "must be a finite number > 0", v)
        check(is_real(self.lambda_E) and self.lambda_E >= 0,
              "lambda_E", "must be a finite number >= 0", self.lambda_E)
        check(is_integer(self.dim) and self.dim in (2, 3), "dim",
              "must be 2 (disk) or 3 (ball)", self.dim)
        rate = (2.0 * self.mu_E + self.lambda_E) / self.xi / self.R**2
        check(np.isfinite(rate) and rate > 0, "xi", "(2 mu_E + lambda_E) / (xi R^2) must be a finite rate > 0", self.xi)

    @property
    def K(self):
        """Longitudinal (P-wave) modulus K = 2 μ_E + λ_E of eq. (43)."""
        return 2.0 * self.mu_E + self.lambda_E

    @property
    def diffusivity(self):
        """K / ξ: eq. (43) is a vector diffusion equation with this coefficient."""
        return self.K / self.xi

    @property
    def q_max(self):
        """Largest initial displacement a R (3e-5 for the paper), used to normalise errors."""
        return self.a * self.R

    def q0(self, r):
        """Initial radial displacement q(r, 0) = a r, eq. (45)."""
        return self.a * np.asarray(r, dtype=float)


def _check_radii(r, R):
    r = np.asarray(r, dtype=float)
    check(np.all(np.isfinite(r)) and np.all(r >= 0), "r", "radii must be finite and >= 0")
    rmax = float(r.max()) if r.size else 0.0
    check(rmax <= R * (1 + _R_TOLERANCE), "r",
          f"radii must be <= R (1 + {_R_TOLERANCE:g}) = {R * (1 + _R_TOLERANCE):g}", rmax)
    return r


def _check_time(t):
    try:
        tf = float(t) if np.ndim(t) == 0 else np.nan
    except (TypeError, ValueError):
        tf = np.nan
    check(np.isfinite(tf) and tf >= 0, "t", "must be a finite scalar time >= 0", t)
    return tf


class RadialFD:
    r"""The paper's refined 1-D finite-difference reference for eqs. (43)-(45).

    Grid: cell centres r_i = (i + 1/2) Δr, i = 0..n-1, Δr = R/n (the paper's
    "cell-centered grid r ∈ [Δr/2, R − Δr/2]", n = 500).

    Space: the *expanded* form of eq. (43) with second-order central stencils,

        (L q)_i = (q_{i+1} − 2 q_i + q_{i−1})/Δr² + (d−1)(q_{i+1} − q_{i−1})/(2 r_i Δr)
                  − (d−1) q_i / r_i²,

    closed by two ghost values:

    * centre: q_{−1} = −q_0 (q is odd in r, so q(0) = 0); exact for odd q;
    * r = R: the face value and face derivative are
      q_R ≈ (q_{n−1} + q_n)/2 and q_r(R) ≈ (q_n − q_{n−1})/Δr, and
      K q_r + (d−1) λ_E q / R = 0 at the face (second order) gives
      q_n = g q_{n−1},  g = (K/Δr − β)/(K/Δr + β),  β = (d−1) λ_E / (2R).

    The stencil is second order away from the centre; next to r = 0 the
    (d−1) q_r / r term has an O(Δr²/r_i) truncation error, which (as usual for
    cell-centred radial schemes) still gives a second-order global error — see
    the eigenvalue-convergence test in ``tests/test_reference.py``.

    Time: backward Euler, (I − Δt (K/ξ) L) q^{k+1} = q^k.  The tridiagonal
    matrix is LU-factored once with LAPACK ``dgbtrf`` and each step is one
    banded ``dgbtrs`` solve (t = 0.5 with Δt = 1e-5, 50 000 steps, takes
    well under a second for n = 500).

    The last computed state is cached, so calls with non-decreasing times
    continue stepping instead of starting again from t = 0.
    """

    def __init__(self, problem=None, n=500, dt=1e-5):
        problem = RadialProblem() if problem is None else problem
        check(isinstance(problem, RadialProblem), "problem", "must be a RadialProblem",
              type(problem).__name__)
        check(is_integer(n) and n >= 2, "n", "must be an integer >= 2", n)
        check(is_real(dt) and dt > 0, "dt", "must be a finite number > 0", dt)
        self.problem = problem
        self.n = int(n)
        self.dt = float(dt)
        self.dr = problem.R / self.n
        self.r = (np.arange(self.n) + 0.5) * self.dr
        beta = (problem.dim - 1) * problem.lambda_E / (2.0 * problem.R)
        kd = problem.K / self.dr
        #: ghost factor q_n = g q_{n-1} from the Robin condition at r = R
        self.ghost_factor = (kd - beta) / (kd + beta)
        self._lower, self._diag, self._upper = self._stencil()
        self._factor()
        self._k = 0
        self._q = problem.q0(self.r)

    # ---- operator ---------------------------------------------------------
    def _stencil(self):
        """Tridiagonal coefficients (lower, diag, upper) of L, ghosts folded in."""
        d = self.problem.dim
        dr, r = self.dr, self.r
        lo = 1.0 / dr**2 - (d - 1) / (2.0 * r * dr)   # coefficient of q_{i-1}
        up = 1.0 / dr**2 + (d - 1) / (2.0 * r * dr)   # coefficient of q_{i+1}
        di = -2.0 / dr**2 - (d - 1) / r**2
        di[0] -= lo[0]                   # q_{-1} = -q_0
        di[-1] += up[-1] * self.ghost_factor   # q_n = g q_{n-1}
        return lo[1:].copy(), di, up[:-1].copy()

    def operator(self):
        """Dense n×n matrix of the discrete radial operator L (for tests/analysis)."""
        A = np.diag(self._diag)
        A += np.diag(self._lower, -1) + np.diag(self._upper, 1)
        return A

    def _factor(self):
        c = self.dt * self.problem.diffusivity
        n = self.n
        ab = np.zeros((4, n))            # LAPACK band storage, kl = ku = 1, plus 1 row for fill
        ab[1, 1:] = -c * self._upper     # A[i, i+1]
        ab[2, :] = 1.0 - c * self._diag  # A[i, i]
        ab[3, :-1] = -c * self._lower    # A[i+1, i]
        lu, piv, info = lapack.dgbtrf(ab, 1, 1)
        if info != 0:  # pragma: no cover - the matrix is strictly diagonally dominant
            raise RuntimeError(f"RadialFD: dgbtrf failed (info={info})")
        self._lu, self._piv = lu, piv

    # ---- time stepping ----------------------------------------------------
    def steps_for(self, times):
        """Number of backward-Euler steps for each time: round(t/Δt).

        Times that are not multiples of Δt are moved to the nearest step; the
        times actually reached are ``steps_for(times) * dt``.
        """
        times = np.atleast_1d(np.asarray(times, dtype=float))
        check(times.ndim == 1, "times", "must be a 1-D sequence of times")
        check(np.all(np.isfinite(times)) and np.all(times >= 0), "times",
              "must be finite and >= 0")
        check(np.all(np.diff(times) >= 0), "times", "must be sorted in ascending order")
        return np.rint(times / self.dt).astype(np.int64)

    def _advance(self, k_target):
        if k_target < self._k:
            self._k, self._q = 0, self.problem.q0(self.r)
        b = self._q.reshape(-1, 1).copy()
        lu, piv, solve = self._lu, self._piv, lapack.dgbtrs
        for _ in range(k_target - self._k):
            b, info = solve(lu, 1, 1, b, piv, overwrite_b=1)
        self._k, self._q = k_target, b[:, 0].copy()
        return self._q

    def solve(self, times):
        """q at the cell centres at the given (ascending) times: array (len(times), n).

        Each time is rounded to the nearest multiple of Δt (see :meth:`steps_for`).
        """
        steps = self.steps_for(times)
        out = np.empty((steps.size, self.n))
        for j, k in enumerate(steps):
            out[j] = self._advance(int(k))
        self.last_times = steps * self.dt
        return out

    # ---- evaluation at arbitrary radii -----------------------------------
    def interpolate(self, q_cells, r):
        """Piecewise-linear interpolation of cell values to radii ``r`` (any shape).

        The cell values are extended by the two ghost values of the scheme,
        q_{−1} = −q_0 at r = −Δr/2 and q_n = g q_{n−1} at R + Δr/2, so that
        q(0) = 0 exactly and q(R) = (q_{n−1} + q_n)/2 is the face value used in
        the Robin condition.  Interpolation error is O(Δr²).  Radii slightly
        beyond R (≤ 1 %) are extrapolated linearly from the last segment.
        """
        r = _check_radii(r, self.problem.R)
        q_cells = np.asarray(q_cells, dtype=float)
        check(q_cells.shape == (self.n,), "q_cells", f"must have shape ({self.n},)",
              q_cells.shape)
        nodes = np.concatenate(([-0.5 * self.dr], self.r, [self.problem.R + 0.5 * self.dr]))
        vals = np.concatenate(([-q_cells[0]], q_cells, [self.ghost_factor * q_cells[-1]]))
        rf = r.ravel()
        out = np.interp(rf, nodes, vals)
        centre = rf < self.r[0]          # segment (-q_0, q_0): q_0 r / r_0, exactly 0 at r = 0
        out[centre] = q_cells[0] * rf[centre] / self.r[0]
        beyond = rf > nodes[-1]
        if np.any(beyond):
            slope = (vals[-1] - vals[-2]) / self.dr
            out[beyond] = vals[-1] + slope * (rf[beyond] - nodes[-1])
        return out.reshape(r.shape)

    def __call__(self, r, t):
        """q(r, t) at radii ``r`` (any shape) by :meth:`interpolate`; t rounded to a step."""
        t = _check_time(t)
        return self.interpolate(self.solve([t])[0], r)


class RadialExact:
    r"""Separation-of-variables solution of eqs. (43)-(45).

    q(r, t) = Σ_n c_n exp(−(K/ξ) α_n² t) φ(α_n r),  φ = J1 (disk) or j1 (ball),

    where x_n = α_n R > 0 are the roots of the Robin condition eq. (44):

    * disk: K x J1'(x) + λ_E J1(x) = 0, i.e. K x J0(x) = 2 μ_E J1(x);
    * ball: K x j1'(x) + 2 λ_E j1(x) = 0, i.e. K x j0(x) = 4 μ_E j1(x).

    The coefficients follow from orthogonality with weight r^{d−1} dr:

    * disk: ∫_0^R a r J1(αr) r dr = a R² J2(x)/α,
      ∫_0^R J1(αr)² r dr = (R²/2) [J1'(x)² + (1 − 1/x²) J1(x)²];
    * ball: ∫_0^R a r j1(αr) r² dr = a R³ j2(x)/α,
      ∫_0^R j1(αr)² r² dr = (R³/2) [j1(x)² − j0(x) j2(x)].

    Roots are bracketed by sign changes on a grid of step 0.02 in x and refined
    with ``brentq``.  At time t only modes with rate·t < 40 are summed
    (exp(−40) ≈ 4e-18); the series with ``nmodes`` modes is converged to
    rounding for t ≥ :attr:`t_min` (≈ 2e-6 for the paper and nmodes = 1000).
    At t = 0 the initial condition a r is returned exactly (the series itself
    converges only slowly there, since a r violates the Robin condition).
    """

    def __init__(self, problem=None, nmodes=1000):
        problem = RadialProblem() if problem is None else problem
        check(isinstance(problem, RadialProblem), "problem", "must be a RadialProblem",
              type(problem).__name__)
        check(is_integer(nmodes) and nmodes >= 1, "nmodes",
              "must be an integer >= 1", nmodes)
        self.problem = problem
        self.nmodes = int(nmodes)
        self.roots = self._find_roots(self.nmodes)
        self.alphas = self.roots / problem.R
        #: decay rates K α_n² / ξ, ascending
        self.rates = problem.diffusivity * self.alphas**2
        self.coeffs = self.projection_integrals() / self.norms()

    # ---- modes --------------------------------------------------------------
    def _phi(self, x, deriv=False):
        if self.problem.dim == 2:
            return special.jvp(1, x) if deriv else special.j1(x)
        return special.spherical_jn(1, x, derivative=deriv)

    def robin(self, x):
        """The Robin function K x φ'(x) + (d−1) λ_E φ(x) whose positive roots are x_n."""
        p = self.problem
        return p.K * x * self._phi(x, deriv=True) + (p.dim - 1) * p.lambda_E * self._phi(x)

    def _find_roots(self, m):
        step = 0.02
        xs = np.arange(step, (m + 2) * np.pi + 2.0, step)
        f = self.robin(xs)
        idx = np.nonzero(np.sign(f[:-1]) * np.sign(f[1:]) < 0)[0]
        roots = np.array([brentq(self.robin, xs[i], xs[i + 1], xtol=1e-14, rtol=1e-15)
                          for i in idx[:m]])
        if roots.size < m or np.any(np.diff(roots) < 1.0):  # pragma: no cover
            raise RuntimeError("RadialExact: root bracketing failed")
        return roots

    def mode(self, k, r):
        """The k-th eigenfunction φ(α_k r) (k = 0 is the slowest)."""
        return self._phi(self.alphas[k] * np.asarray(r, dtype=float))

    def projection_integrals(self):
        """∫_0^R q0(r) φ(α_n r) r^{d−1} dr in closed form (see class docstring)."""
        p, x = self.problem, self.roots
        if p.dim == 2:
            return p.a * p.R**2 * special.jv(2, x) / self.alphas
        return p.a * p.R**3 * special.spherical_jn(2, x) / self.alphas

    def norms(self):
        """∫_0^R φ(α_n r)² r^{d−1} dr in closed form (see class docstring)."""
        p, x = self.problem, self.roots
        if p.dim == 2:
            return 0.5 * p.R**2 * (special.jvp(1, x)**2 + (1 - 1 / x**2) * special.j1(x)**2)
        j = [special.spherical_jn(k, x) for k in (0, 1, 2)]
        return 0.5 * p.R**3 * (j[1]**2 - j[0] * j[2])

    @property
    def slowest_timescale(self):
        """1 / rates[0] = ξ R² / (K x_1²); the paper's ≈ 0.14."""
        return 1.0 / self.rates[0]

    @property
    def t_min(self):
        """Smallest time at which the truncated series is converged to ~1e-16 (37/rates[-1])."""
        return 37.0 / self.rates[-1]

    # ---- evaluation -----------------------------------------------------------
    def modal_sum(self, r, t, nmodes=None):
        """The partial sum with the first ``nmodes`` modes, no truncation or t = 0 special case."""
        t = _check_time(t)
        m = self.nmodes if nmodes is None else int(nmodes)
        check(1 <= m <= self.nmodes, "nmodes", f"must be in [1, {self.nmodes}]", nmodes)
        return self._sum(np.asarray(r, dtype=float), t, m)

    def _sum(self, r, t, m):
        w = self.coeffs[:m] * np.exp(-self.rates[:m] * t)
        flat = r.ravel()
        out = np.empty_like(flat)
        chunk = max(1, 4_000_000 // m)
        for s in range(0, flat.size, chunk):
            rr = flat[s:s + chunk]
            out[s:s + chunk] = self._phi(np.outer(rr, self.alphas[:m])) @ w
        return out.reshape(r.shape)

    def __call__(self, r, t):
        """q(r, t) at radii ``r`` (any shape); exact initial condition at t = 0.

        Radii slightly beyond R (≤ 1 %) are evaluated with the same series.
        """
        t = _check_time(t)
        r = _check_radii(r, self.problem.R)
        if t == 0.0:
            return self.problem.q0(r)
        m = max(1, int(np.searchsorted(self.rates * t, 40.0)))
        return self._sum(r, t, m)


@lru_cache(maxsize=8)
def _exact_for(problem):
    return RadialExact(problem)


def radial_displacement_field(problem_or_ref, s, center, t):
    """Displacement vectors q(|s − c|, t) (s − c)/|s − c| at points ``s``.

    ``problem_or_ref`` is a :class:`RadialProblem` (the exact series is used,
    built once per problem) or any reference with a ``problem`` attribute and
    ``__call__(r, t)`` (:class:`RadialFD`, :class:`RadialExact`).  ``s`` is an
    (M, d) array of reference points, ``center`` the disk/ball centre (d,),
    ``t`` a scalar time.  Returns an (M, d) array, zero at r = 0.
    """
    if isinstance(problem_or_ref, RadialProblem):
        ref = _exact_for(problem_or_ref)
    else:
        check(hasattr(problem_or_ref, "problem") and callable(problem_or_ref),
              "problem_or_ref", "must be a RadialProblem or a reference with __call__(r, t)",
              type(problem_or_ref).__name__)
        ref = problem_or_ref
    d = ref.problem.dim
    s = np.asarray(s, dtype=float)
    c = np.asarray(center, dtype=float)
    check(s.ndim == 2 and s.shape[1] == d, "s", f"must have shape (M, {d})", s.shape)
    check(c.shape == (d,), "center", f"must have shape ({d},)", c.shape)
    x = s - c
    r = np.sqrt(np.einsum("ij,ij->i", x, x))
    q = ref(r, t)
    scale = np.divide(q, r, out=np.zeros_like(r), where=r > 0)
    return x * scale[:, None]


def normalized_errors(q_num, q_ref, dA, q_max, comm=None):
    """L2 and L∞ norms of the displacement error, normalised by ``q_max``.

    With e_k = q_num_k − q_ref_k (vectors, (M, d), or scalars, (M,)) and
    quadrature weights dA_k (areas in 2-D, volumes in 3-D; a scalar or None
    means equal weights):

    * ``Linf`` = max_k |e_k| / q_max,
    * ``L2``   = sqrt( Σ_k |e_k|² dA_k / Σ_k dA_k ) / q_max,

    i.e. the area-weighted RMS of the error vector — the definition used here
    for the norms of the paper's Figs. 4-5.  With ``comm`` the arrays are each
    rank's owned nodes and the sums and maximum run over all ranks (collective).
    Returns ``dict(L2=..., Linf=...)``.
    """
    e = np.asarray(q_num, dtype=float) - np.asarray(q_ref, dtype=float)
    check(e.ndim in (1, 2) and (e.shape[0] > 0 or comm is not None), "q_num",
          "must be an (M,) or (M, d) array matching q_ref", e.shape)
    check(is_real(q_max) and q_max > 0, "q_max", "must be a finite number > 0", q_max)
    e2 = e**2 if e.ndim == 1 else np.einsum("ij,ij->i", e, e)
    if dA is None:
        w = np.ones_like(e2)
    else:
        w = np.broadcast_to(np.asarray(dA, dtype=float), e2.shape)
    sums = np.array([np.sum(e2 * w), np.sum(w)])
    emax = float(e2.max()) if e2.size else 0.0
    if comm is not None and comm.size > 1:
        sums = comm.allreduce(sums, op=MPI.SUM)
        emax = comm.allreduce(emax, op=MPI.MAX)
    check(np.all(w >= 0) and sums[1] > 0, "dA", "weights must be >= 0 with a positive sum")
    return {"L2": float(np.sqrt(sums[0] / sums[1]) / q_max), "Linf": float(np.sqrt(emax) / q_max)}
