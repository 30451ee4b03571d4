"""Moment conditions, support and continuity of the regularized delta kernels."""

from pathlib import Path

import numpy as np
import pytest

import fem_poroib.fluid.distributed as distributed
import fem_poroib.fluid.transfer as transfer
from fem_poroib.errors import ParameterError
from fem_poroib.fluid import PeriodicGrid
from fem_poroib.fluid.kernels import (DEFAULT_KERNEL, KERNELS, KID_PESKIN4, DeltaKernel, get_kernel, stencil,
                                      stencil_weights)
from fem_poroib.fluid.transfer import Transfer

NAMES = ["peskin4", "peskin3", "cosine"]
R = np.random.default_rng(12345).uniform(-3.0, 3.0, 2000)
J = np.arange(-6, 7)


def _shifted(kernel, r=R):
    """phi(r - j) for every r (rows) and integer j (columns)."""
    return kernel.phi(r[:, None] - J[None, :])


def test_registry():
    assert DEFAULT_KERNEL == "peskin4"
    assert set(KERNELS) == set(NAMES)
    assert [KERNELS[n].width for n in NAMES] == [4, 3, 4]
    assert len({k.kid for k in KERNELS.values()}) == 3
    for n in NAMES:
        k = get_kernel(n)
        assert isinstance(k, DeltaKernel) and k.name == n and k.description
    with pytest.raises(Exception):
        KERNELS["peskin4"].width = 3     # frozen


@pytest.mark.parametrize("bad", ["peskin5", "", None, 4])
def test_unknown_kernel(bad):
    with pytest.raises(ParameterError) as e:
        get_kernel(bad)
    msg = str(e.value)
    assert msg.startswith("kernel") and "peskin4, peskin3, cosine" in msg
    assert "\n" not in msg


@pytest.mark.parametrize("name", NAMES)
def test_zeroth_moment(name):
    P = _shifted(KERNELS[name])
    np.testing.assert_allclose(P.sum(axis=1), 1.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", ["peskin4", "peskin3"])
def test_first_moment(name):
    P = _shifted(KERNELS[name])
    D = R[:, None] - J[None, :]
    np.testing.assert_allclose((D * P).sum(axis=1), 0.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", ["peskin4", "cosine"])
def test_even_odd(name):
    P = _shifted(KERNELS[name])
    even = (J % 2 == 0)
    np.testing.assert_allclose(P[:, even].sum(axis=1), 0.5, rtol=0, atol=1e-14)
    np.testing.assert_allclose(P[:, ~even].sum(axis=1), 0.5, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name,value", [("peskin4", 3.0 / 8.0), ("peskin3", 0.5)])
def test_sum_of_squares(name, value):
    P = _shifted(KERNELS[name])
    np.testing.assert_allclose((P * P).sum(axis=1), value, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", NAMES)
def test_support_symmetry_positivity(name):
    k = KERNELS[name]
    half = k.width / 2.0
    r = np.linspace(-4.0, 4.0, 8001)
    p = k.phi(r)
    assert np.all(p >= 0.0)
    assert np.all(p[np.abs(r) >= half] == 0.0)
    assert np.all(p[np.abs(r) < half - 1e-9] > 0.0)
    np.testing.assert_array_equal(p, k.phi(-r))
    assert k.phi(0.0) == p.max()


@pytest.mark.parametrize("name", NAMES)
def test_continuity(name):
    # at every breakpoint the left and right limits agree (and the kernel vanishes at the support edge)
    k = KERNELS[name]
    brk = {"peskin4": [1.0, 2.0], "peskin3": [0.5, 1.5], "cosine": [2.0]}[name]
    eps = 1e-10
    for b in brk:
        assert abs(k.phi(b - eps) - k.phi(b + eps)) < 1e-8
    # no jumps anywhere: the increments on a fine grid are bounded by a Lipschitz constant
    r = np.linspace(-2.5, 2.5, 200001)
    assert np.max(np.abs(np.diff(k.phi(r)))) < 2.0 * (r[1] - r[0])


def test_phi_scalar_and_array_input():
    assert isinstance(KERNELS["peskin4"].phi(0.3), float)
    assert KERNELS["peskin4"].phi(np.array([0.3])).shape == (1,)



def test_compiled_stencil_status():
    # kernels.stencil: 1 placed, 0 for a position it cannot place (nothing written), -1 for a kernel id
    # without compiled weights of the buffer's width
    X = np.array([[0.3, 7.9], [15.2, -0.4]])
    for name in NAMES:
        w = KERNELS[name].width
        base, wts, S, Q = np.full((2, 2), -7, np.int32), np.full((2, 2, w), -7.0), np.empty(4), np.empty(4)
        assert stencil(X, 1.0, 16, KERNELS[name].kid, 1e12, S, Q, base, wts) == 1
        assert base.min() >= 0 and base.max() < 16
        np.testing.assert_allclose(wts.sum(axis=2), 1.0, atol=1e-15)
        bad = X.copy()
        bad[1, 0] = np.nan
        base[:] = -7
        assert stencil(bad, 1.0, 16, KERNELS[name].kid, 1e12, S, Q, base, wts) == 0 and np.all(base == -7)
        narrow = np.empty((2, 2, w + 1))
        assert stencil(X, 1.0, 16, KERNELS[name].kid, 1e12, S, Q, base, narrow) == -1
    assert stencil(X, 1.0, 16, 99, 1e12, S, Q, base, wts) == -1
    with pytest.raises(ValueError):
        stencil_weights(99, 0.3, np.empty(4))


def test_a_kernel_without_compiled_weights_is_refused():
    g = PeriodicGrid(16, 2)
    phi = KERNELS["peskin4"].formula
    for kid, width, match in ((KID_PESKIN4, 3, "compiled weights"), (99, 4, "compiled weights"),
                              (KID_PESKIN4, 5, "width must be 3 or 4")):
        k = DeltaKernel("trial", width, kid, "a kernel the compiled code does not know", phi)
        with pytest.raises(ParameterError, match="^kernel.*" + match):
            Transfer(g, k)


def test_kernel_formulas_live_in_kernels_py():
    # adding a kernel is one entry in fluid/kernels.py: the transfers name no kernel and no kernel id
    for module in (transfer, distributed):
        text = Path(module.__file__).read_text()
        assert "kid" not in text and "KID_" not in text and "sqrt" not in text, module.__name__
        assert not [n for n in NAMES if n in text], module.__name__
