"""The Runge–Kutta–Chebyshev stage recurrence as one compiled pass over the state.

A stage of rkc2 combines five arrays of the size of the state,
Yⱼ = νⱼ Yⱼ₋₂ + μⱼ Yⱼ₋₁ + (1 − μⱼ − νⱼ) Y₀ + μ̃ⱼΔt F(Yⱼ₋₁) + γ̃ⱼΔt F(Y₀); as NumPy expressions that is
five passes and as many temporaries, which at N = 256 cost a fifth of a force evaluation.  The
loops here make one pass over the arrays flattened (views), adding the terms in the same order as
the NumPy form (no fused multiply–add: ``fastmath`` off), so the results are the same bits.  rkc2-split adds its forcing
g₀ + τ ġ₀ to the velocity term in the same pass.
"""

import numba

__all__ = ["chebyshev_stage", "chebyshev_stage_forced"]


@numba.njit(cache=True, fastmath=False)
def chebyshev_stage(out, prev2, prev1, y0, f, f0, nu, mu, a0, b1, b2):
    """out = ((((ν Yⱼ₋₂ + μ Yⱼ₋₁) + a₀ Y₀) + b₁ F) + b₂ F₀), elementwise over flat arrays; ``out`` may be ``prev2``."""
    for i in range(out.size):
        v = prev2[i] * nu
        v += mu * prev1[i]
        v += a0 * y0[i]
        v += b1 * f[i]
        v += b2 * f0[i]
        out[i] = v


@numba.njit(cache=True, fastmath=False)
def chebyshev_stage_forced(out, prev2, prev1, y0, drag, g0, slope, tau, f0, nu, mu, a0, b1, b2):
    """:func:`chebyshev_stage` with F = D + (g₀ + τ ġ₀) (rkc2-split's stages after the first)."""
    for i in range(out.size):
        f = drag[i] + (g0[i] + tau * slope[i])
        v = prev2[i] * nu
        v += mu * prev1[i]
        v += a0 * y0[i]
        v += b1 * f
        v += b2 * f0[i]
        out[i] = v
