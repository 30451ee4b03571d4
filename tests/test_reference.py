"""Tests for fem_poroib.reference: the relaxing disk/ball of Strychalski et al. (2015), Sec. 3.

Measured values quoted in the comments were produced by these tests
(run with ``pytest -s`` to see the printed numbers).
"""

import numpy as np
import pytest
from scipy import integrate, special

from fem_poroib.errors import ParameterError
from fem_poroib.reference import (RadialExact, RadialFD, RadialProblem,
                                  normalized_errors, radial_displacement_field)

PAPER = RadialProblem()
BALL = RadialProblem(dim=3)


@pytest.fixture(scope="module")
def exact2():
    return RadialExact(PAPER)


@pytest.fixture(scope="module")
def exact3():
    return RadialExact(BALL)


def _be_modal(ex, r, t, dt):
    """Exact modes, but each decayed by backward Euler: c_n (1 + λ_n dt)^(-k) φ_n(r).

    This is the FD solution with the spatial error removed, so FD − this isolates the
    spatial error and this − exact the backward-Euler (time) error.
    """
    k = round(t / dt)
    keep = ex.rates * t < 200.0
    w = ex.coeffs[keep] * (1.0 + ex.rates[keep] * dt) ** (-k)
    return ex.mode(np.nonzero(keep)[0][None, :], np.asarray(r)[:, None]) @ w


# ---- problem --------------------------------------------------------------------
def test_problem_defaults_and_derived():
    assert PAPER.K == pytest.approx(0.15)
    assert PAPER.q_max == pytest.approx(3e-5)
    assert np.allclose(PAPER.q0([0.0, 0.3]), [0.0, 3e-5])


@pytest.mark.parametrize("kwargs, name", [
    ({"mu_E": -1}, "mu_E"), ({"R": 0}, "R"), ({"xi": np.nan}, "xi"), ({"a": -1e-4}, "a"),
    ({"lambda_E": -0.01}, "lambda_E"), ({"dim": 1}, "dim"), ({"dim": 2.5}, "dim"),
])
def test_bad_problem_raises_naming_parameter(kwargs, name):
    with pytest.raises(ParameterError) as err:
        RadialProblem(**kwargs)
    assert name in str(err.value)
    assert "\n" not in str(err.value)


def test_bad_solver_arguments():
    with pytest.raises(ParameterError, match="dt"):
        RadialFD(PAPER, n=20, dt=0)
    with pytest.raises(ParameterError, match="n"):
        RadialFD(PAPER, n=1)
    fd = RadialFD(PAPER, n=20, dt=1e-3)
    with pytest.raises(ParameterError, match="times"):
        fd.solve([0.2, 0.1])
    with pytest.raises(ParameterError, match="r"):
        fd([0.5], 0.1)
    with pytest.raises(ParameterError, match="t"):
        RadialExact(PAPER, nmodes=5)([0.1], -1.0)


# ---- exact series -----------------------------------------------------------------
def test_slowest_timescale(exact2, exact3):
    tau = exact2.slowest_timescale
    print(f"\nslowest timescale: disk {tau:.6f} (x_1 = {exact2.roots[0]:.8f}), "
          f"ball {exact3.slowest_timescale:.6f} (x_1 = {exact3.roots[0]:.8f})")
    # paper, Sec. 3: "approximately 0.14"; measured 0.140108
    assert 0.135 < tau < 0.145
    assert tau == pytest.approx(PAPER.xi * PAPER.R**2 / (PAPER.K * exact2.roots[0] ** 2))


@pytest.mark.parametrize("dim", [2, 3])
def test_roots_satisfy_robin_and_are_complete(dim, exact2, exact3):
    ex = exact2 if dim == 2 else exact3
    p = ex.problem
    # roots of K x φ'(x) + (d-1) λ φ(x) = 0, in the equivalent forms of the docstring
    x = ex.roots
    if dim == 2:
        alt = p.K * x * special.j0(x) - 2 * p.mu_E * special.j1(x)
    else:
        alt = p.K * x * special.spherical_jn(0, x) - 4 * p.mu_E * special.spherical_jn(1, x)
    scale = p.K * np.sqrt(x) if dim == 2 else p.K
    assert np.max(np.abs(alt) / scale) < 1e-10
    # one root per interval of length ~π: none missed, none doubled (Sturm-Liouville spacing)
    gaps = np.diff(x)
    assert np.all(gaps > 2.5) and np.all(gaps < 3.8)
    assert abs(gaps[-1] - np.pi) < 1e-3


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("k", [0, 1, 4, 30, 300])
def test_each_mode_satisfies_robin_condition_by_finite_differences(dim, k, exact2, exact3):
    ex = exact2 if dim == 2 else exact3
    p = ex.problem
    R, h = p.R, 1e-4 * p.R / ex.roots[k]
    dphi = (ex.mode(k, R + h) - ex.mode(k, R - h)) / (2 * h)        # O(h²) central difference
    residual = p.K * dphi + (dim - 1) * p.lambda_E * ex.mode(k, R) / R
    phi_max = np.max(np.abs(ex.mode(k, np.linspace(0, R, 2001))))
    assert abs(residual) / (p.K * ex.alphas[k] * phi_max) < 1e-6
    # and the mode is an eigenfunction of eq. (43): L φ = -α² φ, checked at an interior radius
    r0 = 0.37 * R
    f = lambda r: ex.mode(k, r)
    Lphi = ((f(r0 + h) - 2 * f(r0) + f(r0 - h)) / h**2
            + (dim - 1) * (f(r0 + h) - f(r0 - h)) / (2 * h * r0) - (dim - 1) * f(r0) / r0**2)
    assert Lphi == pytest.approx(-ex.alphas[k] ** 2 * f(r0), rel=1e-4,
                                 abs=1e-6 * ex.alphas[k] ** 2 * phi_max)


@pytest.mark.parametrize("dim", [2, 3])
def test_closed_form_coefficient_integrals_match_quadrature(dim, exact2, exact3):
    ex = exact2 if dim == 2 else exact3
    p = ex.problem
    proj, norms = ex.projection_integrals(), ex.norms()
    for k in (0, 1, 2, 9, 49):
        phi = lambda r: ex.mode(k, r)
        wgt = lambda r: r ** (dim - 1)
        q_proj, _ = integrate.quad(lambda r: p.q0(r) * phi(r) * wgt(r), 0, p.R,
                                   limit=400, epsabs=0, epsrel=1e-10)
        q_norm, _ = integrate.quad(lambda r: phi(r) ** 2 * wgt(r), 0, p.R,
                                   limit=400, epsabs=0, epsrel=1e-10)
        assert proj[k] == pytest.approx(q_proj, rel=1e-8, abs=1e-14 * abs(q_norm))
        assert norms[k] == pytest.approx(q_norm, rel=1e-8)
    # orthogonality with weight r^{d-1} (the Robin modes are a Sturm-Liouville family)
    cross, _ = integrate.quad(lambda r: ex.mode(0, r) * ex.mode(3, r) * r ** (dim - 1), 0, p.R,
                              limit=200, epsabs=1e-15)
    assert abs(cross) < 1e-10 * np.sqrt(norms[0] * norms[3])


@pytest.mark.parametrize("dim", [2, 3])
def test_modal_sum_at_t0_approximates_initial_condition(dim, exact2, exact3):
    ex = exact2 if dim == 2 else exact3
    p = ex.problem
    r = np.linspace(0.01, 0.8, 60) * p.R           # interior: away from the Gibbs layer at r = R
    errs = [np.max(np.abs(ex.modal_sum(r, 0.0, nmodes=m) - p.q0(r))) / p.q_max for m in (100, 1000)]
    print(f"\ndim {dim}: |series(t=0) - a r|/q_max, 100 modes {errs[0]:.2e}, 1000 modes {errs[1]:.2e}")
    # measured: disk 8.4e-5 -> 9.4e-7, ball 1.7e-3 -> 1.7e-5 (slow: a r violates eq. 44)
    assert errs[1] < 1e-4 and errs[1] < 0.05 * errs[0]
    # the t = 0 special case returns the initial condition exactly
    assert np.array_equal(ex(r, 0.0), p.q0(r))


def test_series_truncation_is_converged(exact2):
    r = np.linspace(0, PAPER.R, 11)
    for t in (exact2.t_min, 1e-3, 0.1):
        assert np.allclose(exact2(r, t), exact2.modal_sum(r, t), rtol=0, atol=1e-15 * PAPER.q_max)
    assert exact2.t_min < 1e-5
    # fewer modes agree at t = 1e-3 (only ~50 modes are not negligible there)
    small = RadialExact(PAPER, nmodes=200)
    assert np.allclose(small(r, 1e-3), exact2(r, 1e-3), rtol=0, atol=1e-14 * PAPER.q_max)


# ---- finite differences vs exact ------------------------------------------------------
def test_fd_matches_exact_paper_resolution(exact2):
    """n = 500, dt = 1e-5 (the paper's refined reference) against the series.

    The difference is almost all backward-Euler time error: a mode with rate λ has
    relative error ≈ λ² t dt / 2 · exp(-λ t), at most λ dt / (2e); the FD solution
    agrees with 'exact modes + backward-Euler decay' (_be_modal) to < 3e-6 q_max
    (the O(Δr²) spatial error).  Measured |FD - exact|/q_max:
    2.46e-5, 1.22e-5, 1.07e-5, 2.89e-6 at t = 0.01, 0.05, 0.1, 0.5.
    """
    fd = RadialFD(PAPER, n=500, dt=1e-5)
    times = [0.01, 0.05, 0.1, 0.5]
    Q = fd.solve(times)
    assert Q.shape == (4, 500)
    bounds = [3e-5, 1.5e-5, 1.3e-5, 4e-6]
    for t, q, bound in zip(times, Q, bounds):
        qe = exact2(fd.r, t)
        total = np.max(np.abs(q - qe)) / PAPER.q_max
        space = np.max(np.abs(q - _be_modal(exact2, fd.r, t, fd.dt))) / PAPER.q_max
        print(f"\nt={t}: |FD-exact|/q_max = {total:.3e}  (spatial part {space:.3e})")
        assert total < bound
        assert space < 1e-6


def test_fd_converges_when_dr_and_dt_are_halved(exact2):
    errs = []
    for n, dt in [(40, 4e-4), (80, 2e-4), (160, 1e-4)]:
        fd = RadialFD(PAPER, n=n, dt=dt)
        Q = fd.solve([0.05, 0.1])
        errs.append(max(np.max(np.abs(q - exact2(fd.r, t))) for t, q in zip((0.05, 0.1), Q))
                    / PAPER.q_max)
    print("\nFD errors, halving dr and dt:", ", ".join(f"{e:.3e}" for e in errs))
    # first order overall (backward Euler dominates): ratio ≈ 2
    assert 1.8 < errs[0] / errs[1] < 2.3 and 1.8 < errs[1] / errs[2] < 2.3


@pytest.mark.parametrize("dim", [2, 3])
def test_fd_operator_is_second_order_in_space(dim, exact2, exact3):
    """The slowest eigenvalues of the discrete operator converge like Δr² (measured ratio 4.0)."""
    ex = exact2 if dim == 2 else exact3
    p = ex.problem
    errs = []
    for n in (40, 80, 160):
        A = RadialFD(p, n=n).operator()
        ev = np.sort(-np.linalg.eigvals(A).real)[:3]
        errs.append(np.max(np.abs(ev / ex.alphas[:3] ** 2 - 1)))
    assert 3.8 < errs[0] / errs[1] < 4.2 and 3.8 < errs[1] / errs[2] < 4.2


def test_fd_3d_ball_matches_exact(exact3):
    """Coarser 3-D check: n = 100, dt = 1e-4.  Measured 3.1e-4, 1.8e-4, 1.7e-4, 1.1e-5."""
    fd = RadialFD(BALL, n=100, dt=1e-4)
    times = [0.01, 0.05, 0.1, 0.5]
    for t, q, bound in zip(times, fd.solve(times), [4e-4, 2.5e-4, 2.2e-4, 2e-5]):
        err = np.max(np.abs(q - exact3(fd.r, t))) / BALL.q_max
        space = np.max(np.abs(q - _be_modal(exact3, fd.r, t, fd.dt))) / BALL.q_max
        assert err < bound and space < 3.5e-5


def test_fd_time_rounding_caching_and_interpolation(exact2):
    fd = RadialFD(PAPER, n=200, dt=1e-4)
    a = fd.solve([0.1])[0]
    b = fd.solve([0.10004])[0]            # rounded to the nearest step, 1000 steps
    assert np.array_equal(a, b) and fd.last_times[0] == pytest.approx(0.1)
    c = fd.solve([0.05])[0]               # earlier time: restarts from t = 0
    assert np.array_equal(c, RadialFD(PAPER, n=200, dt=1e-4).solve([0.05])[0])
    assert np.array_equal(fd.solve([0.0])[0], PAPER.q0(fd.r))
    # interpolation: q(0) = 0, O(Δr²) accurate, shape kept, boundary point included
    r = np.array([[0.0, 0.3 * PAPER.R], [0.77 * PAPER.R, PAPER.R]])
    q = fd(r, 0.1)
    assert q.shape == r.shape and q[0, 0] == 0.0 and fd(0.0, 0.1) == 0.0
    qe_fine = exact2(r, 0.1)
    fd_err = np.max(np.abs(q - _be_modal(exact2, r.ravel(), 0.1, fd.dt).reshape(r.shape)))
    assert fd_err / PAPER.q_max < 2e-5
    assert np.max(np.abs(q - qe_fine)) / PAPER.q_max < 2e-4
    # radii a hair beyond R are extrapolated, not rejected
    assert np.isfinite(fd([PAPER.R * (1 + 1e-9)], 0.1)).all()


# ---- helpers for the IB demos --------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_radial_displacement_field(dim):
    p = PAPER if dim == 2 else BALL
    rng = np.random.default_rng(0)
    c = np.full(dim, 0.5)
    s = c + rng.uniform(-0.17, 0.17, size=(50, dim))   # |s - c| < R
    s[0] = c
    U = radial_displacement_field(p, s, c, 0.0)
    assert U.shape == s.shape and np.all(U[0] == 0)
    assert np.allclose(U, p.a * (s - c))                        # q0 = a r  ->  a (s - c)
    ex = RadialExact(p, nmodes=200)
    U = radial_displacement_field(ex, s, c, 0.05)
    r = np.linalg.norm(s - c, axis=1)
    assert np.allclose(np.linalg.norm(U, axis=1), np.abs(ex(r, 0.05)))
    assert np.allclose(np.einsum("ij,ij->i", U, s - c), ex(r, 0.05) * r)    # radial direction
    fd = RadialFD(p, n=50, dt=1e-3)
    assert radial_displacement_field(fd, s, c, 0.05).shape == s.shape
    with pytest.raises(ParameterError, match="s"):
        radial_displacement_field(p, s[:, :1], c[:1], 0.0)


def test_normalized_errors():
    q_ref = np.zeros((4, 2))
    q_num = np.array([[3.0, 4.0], [0, 0], [0, 0], [0, 1.0]])   # |e| = 5, 0, 0, 1
    dA = np.array([1.0, 1.0, 1.0, 2.0])
    e = normalized_errors(q_num, q_ref, dA, q_max=2.0)
    assert e["Linf"] == pytest.approx(2.5)
    assert e["L2"] == pytest.approx(np.sqrt((25 + 2) / 5) / 2)
    assert normalized_errors(q_num, q_ref, None, 1.0)["L2"] == pytest.approx(np.sqrt(26 / 4))
    assert normalized_errors(np.array([1.0, -1.0]), np.zeros(2), 0.5, 1.0) == {"L2": 1.0, "Linf": 1.0}
    with pytest.raises(ParameterError, match="q_max"):
        normalized_errors(q_num, q_ref, dA, 0.0)
