"""Elastic tension of a closed curve: the membrane and cortex of the blebbing cell (eqs. 51–52)."""

import numba
import numpy as np

from ..errors import check, is_real

__all__ = ["CurveTension"]


class CurveTension:
    """Elastic tension of a closed :class:`~fem_poroib.structures.Curve` (eqs. 51–52).

    On segment i of reference length Δs_i and current length ℓ_i, the stretch is λ_i = ℓ_i/Δs_i
    (the discrete |∂X/∂s|) and the energy

        E = Σ_i Δs_i [γ λ_i + k/2 (λ_i − 1)²]

    gives the tension T_i = ∂(E_i/Δs_i)/∂λ_i = γ + k(λ_i − 1) of eq. (52) and the nodal forces
    F̃_k = −∂E/∂X_k = T_k τ_k − T_{k−1} τ_{k−1} (τ the unit tangents): the difference form of
    ∂(T τ)/∂s ds (eq. 51), second-order accurate for a smooth curve with uniform Δs.
    """

    def __init__(self, curve, gamma, k):
        check(is_real(gamma) and gamma >= 0, "gamma", "resting tension must be finite and >= 0", gamma)
        check(is_real(k) and k >= 0, "k", "stiffness must be finite and >= 0", k)
        self.curve = curve
        self.acts_on = curve
        self.gamma = float(gamma)
        self.k = float(k)
        self._F = None

    def _segments(self):
        X = self.curve.X
        e = np.roll(X, -1, axis=0) - X
        length = np.linalg.norm(e, axis=1)
        return e, length

    def tension(self):
        _, length = self._segments()
        return self.gamma + self.k * (length / self.curve.seg0 - 1.0)

    def fingerprint(self):
        return {"gamma": self.gamma, "k": self.k}

    def energy(self):
        _, length = self._segments()
        lam = length / self.curve.seg0
        return float(np.sum(self.curve.seg0 * (self.gamma * lam + 0.5 * self.k * (lam - 1.0) ** 2)))

    def compute(self):
        """Nodal forces (M, 2), the same on every rank (a compiled loop; :meth:`compute_numpy` is the same sum)."""
        if self._F is None:
            self._F = np.empty_like(self.curve.X)
        _curve_forces(self.curve.X, self.curve.seg0, self.gamma, self.k, self._F)
        return self._F

    def compute_numpy(self):
        e, length = self._segments()
        T = self.gamma + self.k * (length / self.curve.seg0 - 1.0)
        Ttau = (T / length)[:, None] * e
        return Ttau - np.roll(Ttau, 1, axis=0)


@numba.njit(cache=True)
def _curve_forces(X, seg0, gamma, k, F):
    """F_i = T_i τ_i − T_{i−1} τ_{i−1} on a closed curve, T = γ + k(ℓ/Δs − 1) (eqs. 51–52)."""
    M = X.shape[0]
    F[:] = 0.0
    for i in range(M):
        j = i + 1 if i + 1 < M else 0
        ex = X[j, 0] - X[i, 0]
        ey = X[j, 1] - X[i, 1]
        length = np.sqrt(ex * ex + ey * ey)
        c = (gamma + k * (length / seg0[i] - 1.0)) / length
        F[i, 0] += c * ex
        F[i, 1] += c * ey
        F[j, 0] -= c * ex
        F[j, 1] -= c * ey


