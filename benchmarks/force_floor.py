"""The floor of the elastic force: one ∂W/∂A per cell and the scatter, neo-Hookean written out by hand.

Only for measuring (benchmarks/step_cost.py): the loop does what the compiled path must do per cell
(form A from the reference gradients, evaluate P(A), scatter −|K| P ∇φ_a) with P of eq. (20) coded
inline, no kernel call, so its time per cell estimates what the arithmetic and the memory traffic
need.  The package's force never uses it: there the material is its UFL W.
"""

import numba
import numpy as np


@numba.njit(cache=True)
def floor_2d(out, q, cells, grads, volume, mu, lam):
    kappa = mu + lam  # 2μ/n + λ, n = 2
    for c in range(cells.shape[0]):
        n0, n1, n2 = cells[c, 0] * 2, cells[c, 1] * 2, cells[c, 2] * 2
        g00, g01, g10, g11, g20, g21 = grads[c, 0, 0], grads[c, 0, 1], grads[c, 1, 0], grads[c, 1, 1], \
            grads[c, 2, 0], grads[c, 2, 1]
        a0 = 1.0 + q[n0] * g00 + q[n1] * g10 + q[n2] * g20
        a1 = q[n0] * g01 + q[n1] * g11 + q[n2] * g21
        a2 = q[n0 + 1] * g00 + q[n1 + 1] * g10 + q[n2 + 1] * g20
        a3 = 1.0 + q[n0 + 1] * g01 + q[n1 + 1] * g11 + q[n2 + 1] * g21
        J = a0 * a3 - a1 * a2
        inv = 1.0 / J
        tr = a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3
        f1 = mu * inv
        f2 = -0.5 * mu * tr * inv * inv + kappa * (J - 1.0)  # P = f1 A + f2 cof(A)
        v = volume[c]
        p00, p01 = v * (f1 * a0 + f2 * a3), v * (f1 * a1 - f2 * a2)
        p10, p11 = v * (f1 * a2 - f2 * a1), v * (f1 * a3 + f2 * a0)
        out[n0] -= p00 * g00 + p01 * g01
        out[n0 + 1] -= p10 * g00 + p11 * g01
        out[n1] -= p00 * g10 + p01 * g11
        out[n1 + 1] -= p10 * g10 + p11 * g11
        out[n2] -= p00 * g20 + p01 * g21
        out[n2 + 1] -= p10 * g20 + p11 * g21


@numba.njit(cache=True)
def floor_3d(out, q, cells, grads, volume, mu, lam):
    kappa = 2.0 * mu / 3.0 + lam
    a = np.zeros(9)
    p = np.zeros(9)
    for c in range(cells.shape[0]):
        n0, n1, n2, n3 = cells[c, 0] * 3, cells[c, 1] * 3, cells[c, 2] * 3, cells[c, 3] * 3
        for i in range(3):
            q0, q1, q2, q3 = q[n0 + i], q[n1 + i], q[n2 + i], q[n3 + i]
            for j in range(3):
                a[3 * i + j] = (1.0 if i == j else 0.0) + q0 * grads[c, 0, j] + q1 * grads[c, 1, j] \
                    + q2 * grads[c, 2, j] + q3 * grads[c, 3, j]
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
        p[0], p[1], p[2] = f1 * a0 + f2 * c0, f1 * a1 + f2 * c1, f1 * a2 + f2 * c2
        p[3], p[4], p[5] = f1 * a3 + f2 * c3, f1 * a4 + f2 * c4, f1 * a5 + f2 * c5
        p[6], p[7], p[8] = f1 * a6 + f2 * c6, f1 * a7 + f2 * c7, f1 * a8 + f2 * c8
        for b in range(4):
            n = cells[c, b] * 3
            gb0, gb1, gb2 = grads[c, b, 0], grads[c, b, 1], grads[c, b, 2]
            out[n] -= p[0] * gb0 + p[1] * gb1 + p[2] * gb2
            out[n + 1] -= p[3] * gb0 + p[4] * gb1 + p[5] * gb2
            out[n + 2] -= p[6] * gb0 + p[7] * gb1 + p[8] * gb2


FLOOR = {2: floor_2d, 3: floor_3d}
