"""Peskin regularized delta kernels for the immersed-boundary transfer operators.

The spreading operator S (eq. 10 of Strychalski, Copos, Lewis & Guy, J. Comput.
Phys. 282 (2015)) and the interpolation operator S* (eq. 11),

    f(x, t) = S F = \\int_Gamma F(s, t) delta(x - X(s, t)) ds,              (10)
    U(s, t) = S* u = \\int_Omega u(x, t) delta(x - X(s, t)) dx,             (11)

are discretised with Peskin's approximate delta function on a uniform grid of
spacing h = dx = dy (= dz),

    delta_h(x) = prod_d phi(x_d / h) / h,

where phi(r) is a one-dimensional kernel of the distance r measured in grid
units.  Three kernels are provided:

``peskin4`` (the standard 4-point kernel, the default)::

    phi(r) = (3 - 2|r| + sqrt(1 + 4|r| - 4 r^2)) / 8     for 0 <= |r| <= 1
           = (5 - 2|r| - sqrt(-7 + 12|r| - 4 r^2)) / 8   for 1 <= |r| <= 2
           = 0                                          otherwise

  It satisfies sum_j phi(r - j) = 1, sum_j (r - j) phi(r - j) = 0,
  sum_{j even} phi(r - j) = sum_{j odd} phi(r - j) = 1/2 and
  sum_j phi(r - j)^2 = 3/8 for every real r.

``peskin3`` (the Roma-Peskin-Berger 3-point kernel)::

    phi(r) = (1 + sqrt(1 - 3 r^2)) / 3                  for 0 <= |r| <= 1/2
           = (5 - 3|r| - sqrt(-2 + 6|r| - 3 r^2)) / 6    for 1/2 <= |r| <= 3/2
           = 0                                          otherwise

  It satisfies the zeroth and first moment conditions and
  sum_j phi(r - j)^2 = 1/2.

``cosine``::

    phi(r) = (1 + cos(pi r / 2)) / 4   for |r| <= 2,  0 otherwise

  It satisfies the zeroth moment and the even/odd condition, but not the first
  moment condition.

``width`` is the number of grid points in the support along each axis (4, 3,
4); ``kid`` is the small integer that selects the kernel inside numba-compiled
code, so one cached compiled function serves every kernel.

The compiled transfer code (:mod:`fem_poroib.fluid.transfer`) evaluates all
``width`` weights of a point at once with one square root (its
``stencil_weights``); the tests check it against :meth:`DeltaKernel.phi`.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = [
    "DeltaKernel",
    "KERNELS",
    "DEFAULT_KERNEL",
    "KID_PESKIN4",
    "KID_PESKIN3",
    "KID_COSINE",
    "get_kernel",
]

KID_PESKIN4 = 0
KID_PESKIN3 = 1
KID_COSINE = 2


def _phi_peskin4(r):
    a = np.abs(np.asarray(r, dtype=np.float64))
    out = np.zeros_like(a)
    m1 = a <= 1.0
    m2 = (a > 1.0) & (a <= 2.0)
    b = a[m1]
    out[m1] = (3.0 - 2.0 * b + np.sqrt(1.0 + 4.0 * b - 4.0 * b * b)) / 8.0
    b = a[m2]
    out[m2] = (5.0 - 2.0 * b - np.sqrt(np.maximum(-7.0 + 12.0 * b - 4.0 * b * b, 0.0))) / 8.0
    return out


def _phi_peskin3(r):
    a = np.abs(np.asarray(r, dtype=np.float64))
    out = np.zeros_like(a)
    m1 = a <= 0.5
    m2 = (a > 0.5) & (a <= 1.5)
    b = a[m1]
    out[m1] = (1.0 + np.sqrt(np.maximum(1.0 - 3.0 * b * b, 0.0))) / 3.0
    b = a[m2]
    out[m2] = (5.0 - 3.0 * b - np.sqrt(np.maximum(-2.0 + 6.0 * b - 3.0 * b * b, 0.0))) / 6.0
    return out


def _phi_cosine(r):
    a = np.abs(np.asarray(r, dtype=np.float64))
    out = np.zeros_like(a)
    m = a <= 2.0
    out[m] = (1.0 + np.cos(0.5 * np.pi * a[m])) / 4.0
    return out


_NUMPY_PHI = {KID_PESKIN4: _phi_peskin4, KID_PESKIN3: _phi_peskin3, KID_COSINE: _phi_cosine}


@dataclass(frozen=True)
class DeltaKernel:
    """A 1-D regularized delta kernel phi(r), r in grid units.

    ``width`` is the support in grid points along one axis, ``kid`` the integer
    identifier that selects the kernel inside compiled code.
    """

    name: str
    width: int
    kid: int
    description: str

    def phi(self, r):
        """Vectorised phi(r): array (or scalar) of distances in grid units -> float64 array."""
        out = _NUMPY_PHI[self.kid](r)
        return out if np.ndim(r) else float(out)


KERNELS = {
    "peskin4": DeltaKernel(
        "peskin4", 4, KID_PESKIN4,
        "Peskin's standard 4-point kernel (zeroth, first moment, even/odd, sum phi^2 = 3/8)"),
    "peskin3": DeltaKernel(
        "peskin3", 3, KID_PESKIN3,
        "Roma-Peskin-Berger 3-point kernel (zeroth, first moment, sum phi^2 = 1/2)"),
    "cosine": DeltaKernel(
        "cosine", 4, KID_COSINE,
        "4-point cosine kernel (1 + cos(pi r/2))/4 (zeroth moment, even/odd)"),
}

DEFAULT_KERNEL = "peskin4"


def get_kernel(name=DEFAULT_KERNEL):
    """Return the :class:`DeltaKernel` called ``name`` (a DeltaKernel is returned as is)."""
    if isinstance(name, DeltaKernel):
        return name
    if not isinstance(name, str) or name not in KERNELS:
        raise ParameterError("kernel", "must be one of " + ", ".join(KERNELS), name)
    return KERNELS[name]
