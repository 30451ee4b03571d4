"""Periodic grid and the Fourier-spectral Stokes solver mu Lap u - grad p + f = 0, div u = 0."""

import numpy as np
import pytest

import fem_poroib.fluid.stokes as fluid
from fem_poroib.errors import ParameterError
from fem_poroib.fluid import PeriodicGrid, StokesFFT, empty_grid, fftw_available

TOL = 1e-13

_NO_FFTW = pytest.mark.skipif(not fftw_available(), reason="pyfftw is not installed")
# every analytic test runs on every available backend
BACKENDS = ["scipy", pytest.param("fftw", marks=_NO_FFTW)]


def _k(g):
    """Full complex-FFT wave vectors (numpy.fft order), independent of the solver's own tables."""
    k1 = 2 * np.pi * np.fft.fftfreq(g.N, d=g.h)
    return np.meshgrid(*([k1] * g.dim), indexing="ij")


def _spec_residual(g, mu, f, u, p):
    """mu Lap u - grad p + f and div u, evaluated spectrally with numpy.fft."""
    K = _k(g)
    k2 = sum(k * k for k in K)
    ax = tuple(range(-g.dim, 0))
    uh = np.fft.fftn(u, axes=ax)
    ph = np.fft.fftn(p)
    fh = np.fft.fftn(f, axes=ax)
    res = np.stack([-mu * k2 * uh[a] - 1j * K[a] * ph + fh[a] for a in range(g.dim)])
    div = sum(1j * K[a] * uh[a] for a in range(g.dim))
    n = g.N ** g.dim
    return np.abs(np.fft.ifftn(res, axes=ax)).max(), np.abs(div).max() / n


def _band_limited(g, rng, mmax):
    """A random real vector field with only modes 0 < |m_d| <= mmax (a divergence-free + gradient mixture)."""
    f = rng.standard_normal(g.vector_shape)
    ax = tuple(range(1, g.dim + 1))
    fh = np.fft.fftn(f, axes=ax)
    m = np.fft.fftfreq(g.N, d=1.0 / g.N)
    M = np.meshgrid(*([m] * g.dim), indexing="ij")
    keep = np.ones(g.shape, dtype=bool)
    for a in range(g.dim):
        keep &= np.abs(M[a]) <= mmax
    keep.flat[0] = False
    fh[:, ~keep] = 0.0
    return np.fft.ifftn(fh, axes=ax).real


# --- PeriodicGrid ---------------------------------------------------------------------------------

def test_grid_basics():
    g = PeriodicGrid(16, 3, 2.0)
    assert g.h == 2.0 / 16 and g.shape == (16, 16, 16) and g.vector_shape == (3, 16, 16, 16)
    xs = g.coordinates()
    assert len(xs) == 3 and np.allclose(xs[0], np.arange(16) * g.h)
    X, Y, Z = g.coordinates(mesh=True)
    assert X.shape == g.shape and X[3, 0, 0] == 3 * g.h and Y[0, 5, 0] == 5 * g.h and Z[0, 0, 7] == 7 * g.h
    assert PeriodicGrid(np.int64(8)).N == 8 and type(PeriodicGrid(np.int64(8)).N) is int
    assert PeriodicGrid(8) == PeriodicGrid(8, 2, 1.0)


@pytest.mark.parametrize("N", [7, 6, 0, -8, 9, 8.0, "16", True, None])
def test_grid_bad_N(N):
    with pytest.raises(ParameterError) as e:
        PeriodicGrid(N)
    assert str(e.value).startswith("N:") and "even integer >= 8" in str(e.value)


@pytest.mark.parametrize("kw,name", [({"dim": 1}, "dim"), ({"dim": 4}, "dim"), ({"L": 0.0}, "L"),
                                     ({"L": -1.0}, "L"), ({"L": float("inf")}, "L"), ({"L": "1"}, "L")])
def test_grid_bad_other(kw, name):
    with pytest.raises(ParameterError, match=f"^{name}:"):
        PeriodicGrid(16, **kw)


@pytest.mark.parametrize("mu", [0.0, -1.0, float("nan"), float("inf"), "1", None, True])
def test_bad_mu(mu):
    with pytest.raises(ParameterError) as e:
        StokesFFT(PeriodicGrid(8), mu)
    assert str(e.value).startswith("mu:") and "viscosity" in str(e.value)


def test_bad_input_shape():
    S = StokesFFT(PeriodicGrid(8), 1.0)
    with pytest.raises(ParameterError, match="^f"):
        S.solve(np.zeros((2, 8, 16)))
    with pytest.raises(ParameterError, match="^out"):
        S.solve(np.zeros((2, 8, 8)), out=np.zeros((2, 8, 9)))
    with pytest.raises(ParameterError, match="^grid"):
        StokesFFT((8, 2), 1.0)


# --- analytic solutions ---------------------------------------------------------------------------

@pytest.mark.parametrize("L,mu", [(1.0, 1.0), (2.0, 0.3)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_shear_mode_2d(L, mu, backend):
    g = PeriodicGrid(32, 2, L)
    x, y = g.coordinates(mesh=True)
    k = 2 * np.pi / L
    f = np.stack([np.sin(k * y), np.zeros_like(y)])
    u, p = StokesFFT(g, mu, backend=backend).solve(f, pressure=True)
    np.testing.assert_allclose(u[0], np.sin(k * y) / (mu * k * k), rtol=0, atol=TOL / (mu * k * k))
    np.testing.assert_allclose(u[1], 0.0, atol=TOL)
    np.testing.assert_allclose(p, 0.0, atol=TOL)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixed_mode_2d(backend):
    # f = (cos(2 pi x) sin(4 pi y), 0): a divergence-free part and a pressure part
    g = PeriodicGrid(32)
    x, y = g.coordinates(mesh=True)
    a, b, mu = 2 * np.pi, 4 * np.pi, 0.7
    f = np.stack([np.cos(a * x) * np.sin(b * y), np.zeros_like(x)])
    u, p = StokesFFT(g, mu, backend=backend).solve(f, pressure=True)
    k2 = a * a + b * b
    # Lap p = div f = -a sin(ax) sin(by), and mu Lap u = grad p - f (by hand)
    pp = a * np.sin(a * x) * np.sin(b * y) / k2
    ux = (1 - a * a / k2) * np.cos(a * x) * np.sin(b * y) / (mu * k2)
    uy = -(a * b / k2) * np.sin(a * x) * np.cos(b * y) / (mu * k2)
    np.testing.assert_allclose(u[0], ux, atol=TOL)
    np.testing.assert_allclose(u[1], uy, atol=TOL)
    np.testing.assert_allclose(p, pp, atol=TOL)


@pytest.mark.parametrize("backend", BACKENDS)
def test_shear_mode_3d(backend):
    g = PeriodicGrid(16, 3)
    x, y, z = g.coordinates(mesh=True)
    k = 2 * np.pi
    mu = 2.0
    f = np.stack([np.sin(k * y), np.cos(2 * k * z), np.sin(k * x)])
    u, p = StokesFFT(g, mu, backend=backend).solve(f, pressure=True)
    np.testing.assert_allclose(u[0], np.sin(k * y) / (mu * k * k), atol=TOL)
    np.testing.assert_allclose(u[1], np.cos(2 * k * z) / (mu * 4 * k * k), atol=TOL)
    np.testing.assert_allclose(u[2], np.sin(k * x) / (mu * k * k), atol=TOL)
    np.testing.assert_allclose(p, 0.0, atol=TOL)


@pytest.mark.parametrize("dim,N", [(2, 32), (3, 16)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_gradient_force(dim, N, backend):
    # f = grad phi is balanced by the pressure alone: u = 0, p = phi - mean(phi)
    g = PeriodicGrid(N, dim, 1.5)
    xs = g.coordinates(mesh=True)
    k = 2 * np.pi / g.L
    phi = 0.4 + np.cos(k * xs[0]) * np.sin(2 * k * xs[1])
    grad = [-k * np.sin(k * xs[0]) * np.sin(2 * k * xs[1]), 2 * k * np.cos(k * xs[0]) * np.cos(2 * k * xs[1])]
    if dim == 3:
        phi = phi + np.sin(3 * k * xs[2])
        grad.append(3 * k * np.cos(3 * k * xs[2]))
    f = np.stack(grad)
    u, p = StokesFFT(g, 1.3, backend=backend).solve(f, pressure=True)
    np.testing.assert_allclose(u, 0.0, atol=1e-14)
    np.testing.assert_allclose(p, phi - phi.mean(), atol=1e-13)


@pytest.mark.parametrize("dim,N", [(2, 32), (3, 16)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_random_band_limited(dim, N, backend):
    rng = np.random.default_rng(dim)
    g = PeriodicGrid(N, dim, 1.0)
    mu = 0.37
    f = _band_limited(g, rng, N // 2 - 1)           # every mode except the mean and the Nyquist modes
    u, p = StokesFFT(g, mu, backend=backend).solve(f, pressure=True)
    res, div = _spec_residual(g, mu, f, u, p)
    scale = np.abs(f).max()
    assert res < 1e-13 * scale and div < 1e-13 * scale
    assert abs(u.mean()) < 1e-16 and abs(p.mean()) < 1e-16


@pytest.mark.parametrize("dim,N", [(2, 16), (3, 8)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_operator_real_symmetric_psd(dim, N, backend):
    # with the mean and Nyquist modes zeroed, f -> u is real, symmetric and positive semi-definite,
    # for ANY real f (not only band-limited ones)
    rng = np.random.default_rng(7)
    g = PeriodicGrid(N, dim, 1.0)
    S = StokesFFT(g, 1.0, backend=backend)
    f1 = rng.standard_normal(g.vector_shape)
    f2 = rng.standard_normal(g.vector_shape)
    u1, u2 = S.solve(f1), S.solve(f2)
    a, b = np.sum(f2 * u1), np.sum(f1 * u2)
    assert abs(a - b) <= 1e-13 * np.sqrt(np.sum(f1 * u1) * np.sum(f2 * u2))
    assert np.sum(f1 * u1) > 0
    # the result solves the equations exactly for the force with its mean and Nyquist modes removed
    ax = tuple(range(1, dim + 1))
    fh = np.fft.fftn(f1, axes=ax)
    fh[(slice(None),) + (0,) * dim] = 0.0
    for d in range(dim):
        sl = [slice(None)] * (dim + 1)
        sl[d + 1] = N // 2
        fh[tuple(sl)] = 0.0
    fb = np.fft.ifftn(fh, axes=ax).real
    u, p = S.solve(f1, pressure=True)
    np.testing.assert_array_equal(u, u1)
    res, div = _spec_residual(g, 1.0, fb, u, p)
    assert res < 1e-12 and div < 1e-13


@pytest.mark.parametrize("backend", BACKENDS)
def test_mean_force_dropped(backend):
    g = PeriodicGrid(16)
    f = np.ones(g.vector_shape)
    u, p = StokesFFT(g, 1.0, backend=backend).solve(f, pressure=True)
    assert np.abs(u).max() < 1e-16 and np.abs(p).max() < 1e-16


@pytest.mark.parametrize("backend", BACKENDS)
def test_out_and_options(backend):
    rng = np.random.default_rng(3)
    g = PeriodicGrid(16)
    f = rng.standard_normal(g.vector_shape)
    S = StokesFFT(g, 1.0, backend=backend)
    ref = S.solve(f)
    assert isinstance(ref, np.ndarray) and ref.shape == g.vector_shape and ref.dtype == np.float64
    f_copy = f.copy()
    out = np.full(g.vector_shape, 9.0)
    assert S.solve(f, out=out) is out
    np.testing.assert_array_equal(out, ref)
    u, p = S.solve(f, pressure=True, out=out)
    assert u is out and p.shape == g.shape
    np.testing.assert_array_equal(f, f_copy)            # the input is not overwritten
    np.testing.assert_allclose(StokesFFT(g, 1.0, workers=2, backend=backend).solve(f), ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(StokesFFT(g, 2.0, backend=backend).solve(f), 0.5 * ref, rtol=1e-14, atol=1e-17)


# --- FFT backends ---------------------------------------------------------------------------------

def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@_NO_FFTW
@pytest.mark.parametrize("dim,N,L,mu", [(2, 32, 1.0, 1.0), (2, 64, 2.5, 0.3), (2, 24, 1.0, 0.7), (3, 16, 1.0, 2.0)])
def test_backends_agree(dim, N, L, mu):
    # random (not band-limited) forces: the FFTW and scipy paths give the same u and p
    rng = np.random.default_rng(dim * 100 + N)
    g = PeriodicGrid(N, dim, L)
    Sf, Ss = StokesFFT(g, mu, backend="fftw"), StokesFFT(g, mu, backend="scipy")
    assert Sf.backend == "fftw" and Ss.backend == "scipy"
    for _ in range(2):
        f = rng.standard_normal(g.vector_shape)
        uf, pf = Sf.solve(f, pressure=True)
        us, ps = Ss.solve(f, pressure=True)
        assert _rel(uf, us) < 1e-13 and _rel(pf, ps) < 1e-13
        assert _rel(Sf.solve(f), us) < 1e-13


def test_backend_choice(monkeypatch):
    g = PeriodicGrid(8)
    assert StokesFFT(g, 1.0).backend == ("fftw" if fftw_available() else "scipy")
    assert StokesFFT(g, 1.0, backend="auto").backend == StokesFFT(g, 1.0).backend
    S = StokesFFT(g, 1.0, backend="scipy")
    assert S.backend == "scipy" and S.planner is None
    for bad in ("FFTW", "numpy", "", None, 1):
        with pytest.raises(ParameterError, match="^backend:"):
            StokesFFT(g, 1.0, backend=bad)
    # without pyfftw: "auto" falls back on scipy, "fftw" is an error that names the way out
    monkeypatch.setattr(fluid, "_pyfftw", False)
    assert not fftw_available()
    assert StokesFFT(g, 1.0).backend == "scipy"
    with pytest.raises(ParameterError) as e:
        StokesFFT(g, 1.0, backend="fftw")
    assert str(e.value).startswith("backend:") and "pyfftw is not installed; use 'scipy'" in str(e.value)


@_NO_FFTW
def test_fftw_plans():
    S = StokesFFT(PeriodicGrid(32), 1.0, backend="fftw")
    assert S.planner == "FFTW_MEASURE" and S._fwd.flags == ("FFTW_MEASURE",)
    assert set(S._inv.flags) == {"FFTW_MEASURE", "FFTW_DESTROY_INPUT"}
    assert S._fwd.simd_aligned and S._inv.simd_aligned
    assert S._nthreads == 1 and StokesFFT(PeriodicGrid(32), 1.0, workers=2, backend="fftw")._nthreads == 2
    assert StokesFFT(PeriodicGrid(32), 1.0, workers=-1, backend="fftw")._nthreads >= 1
    assert S._pinv is None                     # the pressure plan is made on the first request only
    S.solve(np.zeros((2, 32, 32)), pressure=True)
    assert S._pinv is not None


@_NO_FFTW
@pytest.mark.parametrize("dim,N", [(2, 16), (3, 8)])
def test_fftw_array_handling(dim, N):
    # aligned / unaligned / non-contiguous inputs and outputs, repeated solves, aliasing: the plans are
    # re-pointed correctly, earlier results are never overwritten and the input is left intact
    rng = np.random.default_rng(5)
    g = PeriodicGrid(N, dim)
    S, R = StokesFFT(g, 0.8, backend="fftw"), StokesFFT(g, 0.8, backend="scipy")
    f1, f2 = rng.standard_normal(g.vector_shape), rng.standard_normal(g.vector_shape)
    r1, r2 = R.solve(f1), R.solve(f2)
    p1 = R.solve(f1, pressure=True)[1]
    u1 = S.solve(f1)
    u2 = S.solve(f2)
    assert _rel(u1, r1) < 1e-13 and _rel(u2, r2) < 1e-13 and u1 is not u2
    assert _rel(S.solve(f1), r1) < 1e-13 and _rel(u1, r1) < 1e-13     # u1 untouched by later solves
    n = int(np.prod(g.vector_shape))
    raw = np.empty(n + 1)
    fu = raw[1:].reshape(g.vector_shape)         # 8-byte shifted: not SIMD-aligned
    fu[...] = f2
    fs = np.empty((dim, 2 * N) + (N,) * (dim - 1))[:, ::2]    # non-contiguous
    fs[...] = f1
    assert _rel(S.solve(fu), r2) < 1e-13 and _rel(S.solve(fs), r1) < 1e-13
    np.testing.assert_array_equal(fu, f2)
    np.testing.assert_array_equal(fs, f1)
    for out in (empty_grid(g.vector_shape), raw[1:].reshape(g.vector_shape).copy(),
                np.empty((dim, 2 * N) + (N,) * (dim - 1))[:, ::2]):
        assert S.solve(f1, out=out) is out and _rel(out, r1) < 1e-13
        u, p = S.solve(f2, pressure=True, out=out)
        assert u is out and _rel(out, r2) < 1e-13
    q1 = S.solve(f1, pressure=True)[1]
    q2 = S.solve(f2, pressure=True)[1]
    assert _rel(q1, p1) < 1e-13 and q1 is not q2
    f = f1.copy()
    assert S.solve(f, out=f) is f and _rel(f, r1) < 1e-13            # out may be the input itself
