"""Periodic grid and the Fourier-spectral Stokes solver mu Lap u - grad p + f = 0, div u = 0."""

import numpy as np
import pytest

from fem_poroib.errors import ParameterError
from fem_poroib.fluid import PeriodicGrid, StokesFFT

TOL = 1e-13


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
def test_shear_mode_2d(L, mu):
    g = PeriodicGrid(32, 2, L)
    x, y = g.coordinates(mesh=True)
    k = 2 * np.pi / L
    f = np.stack([np.sin(k * y), np.zeros_like(y)])
    u, p = StokesFFT(g, mu).solve(f, pressure=True)
    np.testing.assert_allclose(u[0], np.sin(k * y) / (mu * k * k), rtol=0, atol=TOL / (mu * k * k))
    np.testing.assert_allclose(u[1], 0.0, atol=TOL)
    np.testing.assert_allclose(p, 0.0, atol=TOL)


def test_mixed_mode_2d():
    # f = (cos(2 pi x) sin(4 pi y), 0): a divergence-free part and a pressure part
    g = PeriodicGrid(32)
    x, y = g.coordinates(mesh=True)
    a, b, mu = 2 * np.pi, 4 * np.pi, 0.7
    f = np.stack([np.cos(a * x) * np.sin(b * y), np.zeros_like(x)])
    u, p = StokesFFT(g, mu).solve(f, pressure=True)
    k2 = a * a + b * b
    # Lap p = div f = -a sin(ax) sin(by), and mu Lap u = grad p - f (by hand)
    pp = a * np.sin(a * x) * np.sin(b * y) / k2
    ux = (1 - a * a / k2) * np.cos(a * x) * np.sin(b * y) / (mu * k2)
    uy = -(a * b / k2) * np.sin(a * x) * np.cos(b * y) / (mu * k2)
    np.testing.assert_allclose(u[0], ux, atol=TOL)
    np.testing.assert_allclose(u[1], uy, atol=TOL)
    np.testing.assert_allclose(p, pp, atol=TOL)


def test_shear_mode_3d():
    g = PeriodicGrid(16, 3)
    x, y, z = g.coordinates(mesh=True)
    k = 2 * np.pi
    mu = 2.0
    f = np.stack([np.sin(k * y), np.cos(2 * k * z), np.sin(k * x)])
    u, p = StokesFFT(g, mu).solve(f, pressure=True)
    np.testing.assert_allclose(u[0], np.sin(k * y) / (mu * k * k), atol=TOL)
    np.testing.assert_allclose(u[1], np.cos(2 * k * z) / (mu * 4 * k * k), atol=TOL)
    np.testing.assert_allclose(u[2], np.sin(k * x) / (mu * k * k), atol=TOL)
    np.testing.assert_allclose(p, 0.0, atol=TOL)


@pytest.mark.parametrize("dim,N", [(2, 32), (3, 16)])
def test_gradient_force(dim, N):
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
    u, p = StokesFFT(g, 1.3).solve(f, pressure=True)
    np.testing.assert_allclose(u, 0.0, atol=1e-14)
    np.testing.assert_allclose(p, phi - phi.mean(), atol=1e-13)


@pytest.mark.parametrize("dim,N", [(2, 32), (3, 16)])
def test_random_band_limited(dim, N):
    rng = np.random.default_rng(dim)
    g = PeriodicGrid(N, dim, 1.0)
    mu = 0.37
    f = _band_limited(g, rng, N // 2 - 1)           # every mode except the mean and the Nyquist modes
    u, p = StokesFFT(g, mu).solve(f, pressure=True)
    res, div = _spec_residual(g, mu, f, u, p)
    scale = np.abs(f).max()
    assert res < 1e-13 * scale and div < 1e-13 * scale
    assert abs(u.mean()) < 1e-16 and abs(p.mean()) < 1e-16


@pytest.mark.parametrize("dim,N", [(2, 16), (3, 8)])
def test_operator_real_symmetric_psd(dim, N):
    # with the mean and Nyquist modes zeroed, f -> u is real, symmetric and positive semi-definite,
    # for ANY real f (not only band-limited ones)
    rng = np.random.default_rng(7)
    g = PeriodicGrid(N, dim, 1.0)
    S = StokesFFT(g, 1.0)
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


def test_mean_force_dropped():
    g = PeriodicGrid(16)
    f = np.ones(g.vector_shape)
    u, p = StokesFFT(g, 1.0).solve(f, pressure=True)
    assert np.abs(u).max() < 1e-16 and np.abs(p).max() < 1e-16


def test_out_and_options():
    rng = np.random.default_rng(3)
    g = PeriodicGrid(16)
    f = rng.standard_normal(g.vector_shape)
    S = StokesFFT(g, 1.0)
    ref = S.solve(f)
    assert isinstance(ref, np.ndarray) and ref.shape == g.vector_shape and ref.dtype == np.float64
    f_copy = f.copy()
    out = np.full(g.vector_shape, 9.0)
    assert S.solve(f, out=out) is out
    np.testing.assert_array_equal(out, ref)
    u, p = S.solve(f, pressure=True, out=out)
    assert u is out and p.shape == g.shape
    np.testing.assert_array_equal(f, f_copy)            # the input is not overwritten
    np.testing.assert_allclose(StokesFFT(g, 1.0, workers=2).solve(f), ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(StokesFFT(g, 2.0).solve(f), 0.5 * ref, rtol=1e-14, atol=1e-17)
