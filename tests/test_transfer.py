"""Spreading S (eq. 10) and interpolation S* (eq. 11) on the periodic grid."""

import numpy as np
import pytest

from fem_poroib.errors import ParameterError
from fem_poroib.fluid import PeriodicGrid
from fem_poroib.fluid.kernels import KERNELS, stencil_weights
from fem_poroib.fluid.transfer import Transfer

NAMES = list(KERNELS)
CASES = [(2, 32, 1.0), (2, 24, 2.5), (3, 12, 1.0)]


def _setup(dim, N, L, kernel, M=300, seed=0):
    rng = np.random.default_rng(seed)
    g = PeriodicGrid(N, dim, L)
    T = Transfer(g, kernel)
    X = rng.uniform(-0.5 * L, 1.5 * L, (M, dim))      # also outside [0, L): wrapped
    T.set_points(X)
    return rng, g, T, X


def _fields(rng, g, X):
    """Random nodal forces F at the points X and a random grid field u."""
    return rng.standard_normal((X.shape[0], g.dim)), rng.standard_normal(g.vector_shape)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim,N,L", CASES)
def test_adjointness(dim, N, L, name):
    rng, g, T, X = _setup(dim, N, L, name)
    F, u = _fields(rng, g, X)
    f = T.spread(F)
    U = T.interpolate(u)
    lhs = np.sum(f * u) * g.h ** dim
    rhs = np.sum(F * U)
    scale = np.sum(np.abs(f * u)) * g.h ** dim
    assert abs(lhs - rhs) <= 1e-12 * scale


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim,N,L", CASES)
def test_force_conservation(dim, N, L, name):
    # The caller passes the NODAL force F~_k (force density times its area weight), and spreading is
    # f(x_i) = sum_k F~_k delta_h(x_i - X_k) with no further weight: so the grid integral of f equals
    # the sum of the nodal forces exactly (sum_j phi(r - j) = 1).  A spread that multiplied by a
    # quadrature weight again, or spread force densities, would fail this.
    rng, g, T, X = _setup(dim, N, L, name)
    F = rng.standard_normal((X.shape[0], dim))
    f = T.spread(F)
    total = f.reshape(dim, -1).sum(axis=1) * g.h ** dim
    np.testing.assert_allclose(total, F.sum(axis=0), rtol=0, atol=1e-12 * np.abs(F).sum())
    # one point of unit force: grid integral exactly (1, 0[, 0])
    T.set_points(X[:1])
    e = np.zeros((1, dim))
    e[0, 0] = 1.0
    f1 = T.spread(e)
    np.testing.assert_allclose(f1.reshape(dim, -1).sum(axis=1) * g.h ** dim, e[0], atol=1e-14)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim,N,L", CASES)
def test_interpolate_constant(dim, N, L, name):
    rng, g, T, X = _setup(dim, N, L, name)
    c = rng.standard_normal(dim)
    u = np.empty(g.vector_shape)
    for a in range(dim):
        u[a] = c[a]
    U = T.interpolate(u)
    np.testing.assert_allclose(U, np.broadcast_to(c, U.shape), rtol=0, atol=1e-14)


@pytest.mark.parametrize("name,C", [("peskin4", 0.6), ("peskin3", 0.36), ("cosine", 0.7)])
@pytest.mark.parametrize("dim,N,L", CASES)
def test_interpolate_smooth(dim, N, L, name, C):
    # one longest-wavelength mode per component (periodic-safe, locally linear): the interpolation error
    # is the kernel's smoothing error ~ (k h)^2 * sum_j r_j^2 phi(r_j) / 2 per direction, with the second
    # moment <= 0.543 (peskin4, cosine) and <= 1/3 (peskin3)
    rng, g, T, X = _setup(dim, N, L, name)
    xs = g.coordinates(mesh=True)
    k = 2.0 * np.pi / L
    u = np.empty(g.vector_shape)
    exact = np.empty((X.shape[0], dim))
    for a in range(dim):
        b = (a + 1) % dim
        u[a] = np.sin(k * xs[a] + 0.3) * np.cos(k * xs[b])
        exact[:, a] = np.sin(k * X[:, a] + 0.3) * np.cos(k * X[:, b])
    U = T.interpolate(u)
    assert np.max(np.abs(U - exact)) < C * (k * g.h) ** 2


def test_interpolate_second_order():
    errs = []
    for N in (16, 32, 64):
        rng, g, T, X = _setup(2, N, 1.0, "peskin4", M=200, seed=3)
        x, y = g.coordinates(mesh=True)
        u = np.stack([np.sin(2 * np.pi * x), np.cos(2 * np.pi * y)])
        U = T.interpolate(u)
        ex = np.stack([np.sin(2 * np.pi * X[:, 0]), np.cos(2 * np.pi * X[:, 1])], axis=1)
        errs.append(np.max(np.abs(U - ex)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 1.9), rates


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim,N,L", CASES)
def test_periodic_wrap(dim, N, L, name):
    rng, g, T, X = _setup(dim, N, L, name)
    F, u = _fields(rng, g, X)
    f0 = T.spread(F).copy()
    U0 = T.interpolate(u).copy()
    shift = rng.integers(-2, 3, X.shape) * L
    T.set_points(X + shift)
    np.testing.assert_allclose(T.spread(F), f0, rtol=0, atol=1e-12 * np.abs(f0).max())
    np.testing.assert_allclose(T.interpolate(u), U0, rtol=0, atol=1e-12 * np.abs(U0).max())


@pytest.mark.parametrize("name", NAMES)
def test_point_on_node_and_edge(name):
    # points exactly on nodes, on the periodic seam and at -0.0 / L: the stencil stays consistent
    g = PeriodicGrid(16, 2, 1.0)
    T = Transfer(g, name)
    X = np.array([[0.0, 0.0], [-0.0, 1.0], [1.0, 1.0 - 1e-17], [0.5, 0.25], [15 / 16, 1 / 32]])
    T.set_points(X)
    F = np.ones((len(X), 2))
    f = T.spread(F)
    np.testing.assert_allclose(f.reshape(2, -1).sum(axis=1) * g.h ** 2, len(X), atol=1e-13)
    u = np.ones(g.vector_shape)
    np.testing.assert_allclose(T.interpolate(u), 1.0, atol=1e-14)
    # the first three points are the same point (0, 0) up to rounding
    U = T.interpolate(np.random.default_rng(0).standard_normal(g.vector_shape))
    np.testing.assert_allclose(U[1], U[0], atol=1e-14)
    np.testing.assert_allclose(U[2], U[0], atol=1e-14)


def test_out_buffers_and_reuse():
    rng, g, T, X = _setup(2, 16, 1.0, "peskin4", M=50)
    F = rng.standard_normal((50, 2))
    out = np.full(g.vector_shape, 7.0)                  # garbage: must be zeroed by spread
    f = T.spread(F, out=out)
    assert f is out
    np.testing.assert_array_equal(out, T.spread(F))
    u = rng.standard_normal(g.vector_shape)
    Uout = np.full((50, 2), 3.0)
    assert T.interpolate(u, out=Uout) is Uout
    np.testing.assert_array_equal(Uout, T.interpolate(u))
    # fewer points reuse the buffers, more points grow them; results match a fresh Transfer
    for M in (10, 80, 0):
        Y = rng.uniform(0, 1, (M, 2))
        T.set_points(Y)
        T2 = Transfer(g, "peskin4")
        T2.set_points(Y)
        G = rng.standard_normal((M, 2))
        np.testing.assert_array_equal(T.spread(G), T2.spread(G))
        np.testing.assert_array_equal(T.interpolate(u), T2.interpolate(u))
        assert T.num_points == M
    assert not np.any(T.spread(np.zeros((0, 2))))
    with pytest.raises(ParameterError, match="^out"):
        T.spread(np.zeros((0, 2)), out=np.zeros((2, 8, 8)))


def test_bad_input():
    g = PeriodicGrid(16, 2)
    with pytest.raises(ParameterError, match="^kernel"):
        Transfer(g, "gauss")
    T = Transfer(g)
    with pytest.raises(ParameterError, match="^X"):
        T.spread(np.zeros((3, 2)))                      # no points yet
    with pytest.raises(ParameterError, match="^X"):
        T.set_points(np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="^X"):
        T.set_points(np.array([[0.1, np.nan]]))
    with pytest.raises(ParameterError, match="^X"):
        T.set_points(np.array([[0.1, -np.inf]]))
    with pytest.raises(ParameterError, match="^X"):
        T.set_points(np.array([[0.1, 1e300]]))
    T.set_points(np.zeros((3, 2)))
    with pytest.raises(ParameterError, match="^F"):
        T.spread(np.zeros((4, 2)))
    with pytest.raises(ParameterError, match="^u"):
        T.interpolate(np.zeros((2, 8, 8)))


class _FakeComm:
    """A communicator of size 1 that records calls: spread must not reduce."""

    size = 1

    def __init__(self):
        self.calls = 0

    def Get_size(self):
        return 1

    def Allreduce(self, *args, **kwargs):      # pragma: no cover - must not be called
        self.calls += 1


def test_comm_size_one():
    rng, g, T, X = _setup(2, 16, 1.0, "peskin4", M=40)
    F = rng.standard_normal((40, 2))
    ref = T.spread(F)
    fake = _FakeComm()
    Tf = Transfer(g, "peskin4", comm=fake)
    Tf.set_points(X)
    np.testing.assert_array_equal(Tf.spread(F), ref)
    assert fake.calls == 0
    MPI = pytest.importorskip("mpi4py.MPI")
    Ts = Transfer(g, "peskin4", comm=MPI.COMM_SELF)
    Ts.set_points(X)
    np.testing.assert_array_equal(Ts.spread(F), ref)


class _DoublingComm:
    """A fake 2-rank communicator whose in-place Allreduce doubles the buffer (two identical ranks)."""

    size = 2

    def Get_size(self):
        return 2

    def Allreduce(self, sendbuf, recvbuf, op=None):
        recvbuf *= 2.0


def test_comm_reduction_called():
    pytest.importorskip("mpi4py")
    rng, g, T, X = _setup(2, 16, 1.0, "peskin4", M=40)
    F = rng.standard_normal((40, 2))
    ref = T.spread(F)
    Td = Transfer(g, "peskin4", comm=_DoublingComm())
    Td.set_points(X)
    np.testing.assert_allclose(Td.spread(F), 2.0 * ref, rtol=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_stencil_weights(name):
    # the one-sqrt stencil weights equal phi at the stencil distances and cover the whole support
    k = KERNELS[name]
    w = np.empty(k.width)
    s_all = np.concatenate([np.random.default_rng(1).uniform(-5.0, 40.0, 500),
                            [0.0, 0.5, 1.0, 1.5, 3.0 - 1e-16, 7.25]])
    for s in s_all:
        base = stencil_weights(k.kid, s, w)
        d = s - (base + np.arange(k.width))
        np.testing.assert_allclose(w, k.phi(d), rtol=0, atol=2e-15)
        # every node outside the stencil has phi = 0
        assert k.phi(s - (base - 1)) == 0.0 and k.phi(s - (base + k.width)) < 1e-15
        assert abs(w.sum() - 1.0) < 1e-15


def _dense_delta(g, kernel, X):
    """delta_h(x_i - X_k) h^d for every node i and point k, from DeltaKernel.phi with periodic distances."""
    xs = g.coordinates()
    w = None
    for a in range(g.dim):
        r = (xs[a][None, :] - X[:, a][:, None]) / g.h       # (M, N) distances in grid units
        r -= g.N * np.round(r / g.N)                        # nearest periodic image
        phi = kernel.phi(r)
        w = phi if w is None else (w[..., None] * phi.reshape((phi.shape[0],) + (1,) * (w.ndim - 1) + (g.N,)))
    return w                                                # (M, N, .., N)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim,N,L", CASES)
def test_matches_dense_reference(dim, N, L, name):
    # spread and interpolate against a dense evaluation of eqs. (10)-(11) with DeltaKernel.phi, for points
    # whose stencils cross the periodic seam along every axis (the wrapped code paths), points on nodes
    # and in other periodic images
    rng = np.random.default_rng(11)
    g = PeriodicGrid(N, dim, L)
    M = 60
    X = rng.uniform(0.0, L, (M, dim))
    X[:20] = rng.uniform(-1.5 * g.h, 1.5 * g.h, (20, dim))     # near the seam: stencils wrap
    X[20:25] = np.round(X[20:25] / g.h) * g.h                   # on nodes
    X[25:30] += rng.integers(-3, 4, (5, dim)) * L               # other periodic images
    T = Transfer(g, name)
    T.set_points(X)
    K = _dense_delta(g, KERNELS[name], X)
    F = rng.standard_normal((M, dim))
    u = rng.standard_normal(g.vector_shape)
    Kf = K.reshape(M, -1)
    f_ref = (F.T @ Kf).reshape(g.vector_shape) / g.h ** dim
    U_ref = Kf @ u.reshape(dim, -1).T
    f = T.spread(F)
    U = T.interpolate(u)
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-13 * np.abs(f_ref).max())
    np.testing.assert_allclose(U, U_ref, rtol=0, atol=1e-13 * np.abs(U_ref).max())


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim", [2, 3])
def test_weights_are_stencil_weights(dim, name):
    # the compiled stencil of Transfer is that of stencil_weights at the wrapped position
    g = PeriodicGrid(16, dim, 1.0)
    k = KERNELS[name]
    T = Transfer(g, name)
    rng = np.random.default_rng(2)
    for x in np.concatenate([rng.uniform(-2.0, 3.0, (20, dim)), [[0.0] * dim, [1.0 - 1e-17] * dim]]):
        T.set_points(x[None, :])
        f = T.spread(np.ones((1, dim)))[0] * g.h ** dim
        ref = np.ones(())
        for a in range(dim):
            w = np.empty(k.width)
            s = x[a] / g.h
            base = stencil_weights(k.kid, s - g.N * np.floor(s / g.N), w)
            line = np.zeros(g.N)
            line[(base + np.arange(k.width)) % g.N] += w
            ref = np.multiply.outer(ref, line)
        np.testing.assert_allclose(f, ref, rtol=1e-14, atol=1e-16)


@pytest.mark.parametrize("dim", [2, 3])
def test_call_order_and_copy(dim):
    # after set_points, spread and interpolate give the same results in either order and repeatedly,
    # and the positions are copied: changing X afterwards does not change the stencils
    rng, g, T, X = _setup(dim, 16, 1.0, "peskin4", M=70, seed=4)
    F = rng.standard_normal((70, dim))
    u = rng.standard_normal(g.vector_shape)
    f1, U1 = T.spread(F).copy(), T.interpolate(u).copy()
    T2 = Transfer(g, "peskin4")
    Xc = X.copy()
    T2.set_points(Xc)
    Xc[:] = 0.123
    U2 = T2.interpolate(u)
    f2 = T2.spread(F)
    np.testing.assert_array_equal(U1, U2)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(T2.spread(F), f1)
    np.testing.assert_array_equal(T2.interpolate(u), U1)


def test_failed_set_points_forgets_points():
    rng, g, T, X = _setup(2, 16, 1.0, "peskin4", M=10)
    T.spread(np.ones((10, 2)))
    bad = X.copy()
    bad[3, 1] = np.inf
    with pytest.raises(ParameterError, match="^X:.*finite") as e:
        T.set_points(bad)
    assert "inf" in str(e.value)
    assert T.num_points == 0
    with pytest.raises(ParameterError, match="^X:.*set_points"):
        T.spread(np.ones((10, 2)))
    T.set_points(X)
    assert T.num_points == 10
