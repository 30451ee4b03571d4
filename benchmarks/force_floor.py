"""The floor of the elastic force: one ∂W/∂A per cell and the scatter, neo-Hookean written out by hand.

Only for measuring (benchmarks/step_cost.py): the loop does what the compiled path must do per cell
(form A from the reference gradients, evaluate P(A), scatter −|K| P ∇φ_a) with P of eq. (20) coded
inline, no kernel call, so its time per cell estimates what the arithmetic and the memory traffic
need.  The gather of A and the scatter are the compiled path's own (fem_poroib.forces.compiled), so
the two loops differ only in how P is evaluated.  The package's force never uses it: there the
material is its UFL W.

Not cached on disk: numba's cache checks only this file, and would keep a compiled loop whose
inlined gather and scatter (in fem_poroib/forces/compiled.py) have since changed.
"""

import numba
import numpy as np

from fem_poroib.forces.compiled import deformation_2d, deformation_3d, scatter_2d, scatter_3d


@numba.njit
def floor_2d(out, q, cells, grads, volume, mu, lam):
    kappa = mu + lam  # 2μ/n + λ, n = 2
    a = np.zeros(4)
    for c in range(cells.shape[0]):
        deformation_2d(q, cells, grads, c, a)
        a0, a1, a2, a3 = a[0], a[1], a[2], a[3]
        J = a0 * a3 - a1 * a2
        inv = 1.0 / J
        tr = a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3
        f1 = mu * inv
        f2 = -0.5 * mu * tr * inv * inv + kappa * (J - 1.0)  # P = f1 A + f2 cof(A)
        v = volume[c]
        scatter_2d(out, cells, grads, c, (v * (f1 * a0 + f2 * a3), v * (f1 * a1 - f2 * a2),
                                          v * (f1 * a2 - f2 * a1), v * (f1 * a3 + f2 * a0)))


@numba.njit
def floor_3d(out, q, cells, grads, volume, mu, lam):
    kappa = 2.0 * mu / 3.0 + lam
    a = np.zeros(9)
    for c in range(cells.shape[0]):
        deformation_3d(q, cells, grads, c, a)
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8]
        c0, c1, c2 = a4 * a8 - a5 * a7, a5 * a6 - a3 * a8, a3 * a7 - a4 * a6  # cof(A), row-major
        c3, c4, c5 = a2 * a7 - a1 * a8, a0 * a8 - a2 * a6, a1 * a6 - a0 * a7
        c6, c7, c8 = a1 * a5 - a2 * a4, a2 * a3 - a0 * a5, a0 * a4 - a1 * a3
        J = a0 * c0 + a1 * c1 + a2 * c2
        j23 = J ** (-2.0 / 3.0)
        tr = a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3 + a4 * a4 + a5 * a5 + a6 * a6 + a7 * a7 + a8 * a8
        v = volume[c]
        f1 = v * mu * j23
        f2 = v * (-mu / 3.0 * tr * j23 / J + kappa * (J - 1.0))  # P = f1 A + f2 cof(A)
        scatter_3d(out, cells, grads, c, (f1 * a0 + f2 * c0, f1 * a1 + f2 * c1, f1 * a2 + f2 * c2,
                                          f1 * a3 + f2 * c3, f1 * a4 + f2 * c4, f1 * a5 + f2 * c5,
                                          f1 * a6 + f2 * c6, f1 * a7 + f2 * c7, f1 * a8 + f2 * c8))


FLOOR = {2: floor_2d, 3: floor_3d}
