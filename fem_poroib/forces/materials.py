"""Materials: a hyperelastic material is its strain energy density W(A) alone.

A material is ``Material(name, W, parameters)``: any callable ``W(A, p)`` returning a UFL
expression of the deformation gradient A = I + ∇q, with ``p`` a namespace of its named
parameters (held as ``fem.Constant`` by :class:`~fem_poroib.forces.energy.HyperelasticForce`, so
that changing a value does not recompile); a ``W(A)`` of one argument is called so and may have
no parameters.  Built in (n = spatial dimension):

* compressible neo-Hookean (eq. 20):
  W = μ_E/2 (tr(A Aᵀ)/J^{2/n} − n) + κ_E/2 (J − 1)²,  κ_E = 2μ_E/n + λ_E,  J = det A;
* linear elasticity (eq. 21): W = μ_E tr(E²) + λ_E/2 tr(E)²,  E = (A + Aᵀ)/2 − I;
* neo-Hookean with an isotropic active strain g (the contracting ball of the 3-D scenes).
"""

import inspect
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import ufl

from ..errors import ParameterError, check, is_real

__all__ = ["Material", "neo_hookean", "linear_elastic", "contracting_neo_hookean", "MATERIALS", "get_material"]


@dataclass(frozen=True)
class Material:
    """A hyperelastic material: a strain energy density ``W(A, p)`` and its named parameters ``p``."""

    name: str
    W: Callable
    parameters: dict = field(default_factory=dict)
    validate: Callable = None  # validate(parameters, dim): range checks that depend on the dimension

    def __post_init__(self):
        for key, value in self.parameters.items():
            check(np.isfinite(value), key, "must be a finite number", value)
        if self.takes_parameters is False and self.parameters:
            raise ParameterError("parameters", f"material {self.name!r}: W(A) takes no parameters; write W(A, p)",
                                 sorted(self.parameters))

    @property
    def takes_parameters(self):
        """False if W is written W(A) (one parameter without default), True for W(A, p)."""
        try:
            params = [q for q in inspect.signature(self.W).parameters.values() if q.default is q.empty
                      and q.kind in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD)]
        except (TypeError, ValueError):  # builtins without a signature: assume W(A, p)
            return True
        return len(params) != 1


def _neo_hookean_W(A, p):
    n = A.ufl_shape[0]
    J = ufl.det(A)
    kappa = 2 * p.mu_E / n + p.lambda_E
    return p.mu_E / 2 * (ufl.tr(A * A.T) / J ** (2 / n) - n) + kappa / 2 * (J - 1) ** 2


def _linear_W(A, p):
    n = A.ufl_shape[0]
    E = ufl.sym(A) - ufl.Identity(n)
    return p.mu_E * ufl.tr(E * E) + p.lambda_E / 2 * ufl.tr(E) ** 2


def _check_moduli(parameters, dim=2):
    mu_E, lambda_E = parameters["mu_E"], parameters["lambda_E"]
    check(is_real(mu_E) and mu_E > 0, "mu_E", "elastic shear modulus must be finite and > 0", mu_E)
    # Positive bulk modulus of the linearised material: κ_E = 2μ_E/n + λ_E > 0.
    check(is_real(lambda_E) and 2 * mu_E / dim + lambda_E > 0, "lambda_E",
          f"must be finite and > -2*mu_E/{dim} (positive bulk modulus in {dim}-D)", lambda_E)


def _moduli_material(name, W, mu_E, lambda_E):
    parameters = {"mu_E": mu_E, "lambda_E": lambda_E}
    _check_moduli(parameters)
    return Material(name, W, {k: float(v) for k, v in parameters.items()}, validate=_check_moduli)


def neo_hookean(mu_E, lambda_E):
    """Compressible neo-Hookean material of eq. (20)."""
    return _moduli_material("neo-hookean", _neo_hookean_W, mu_E, lambda_E)


def linear_elastic(mu_E, lambda_E):
    """Linear elasticity of eq. (21) (not frame invariant: see the paper's Appendix B)."""
    return _moduli_material("linear", _linear_W, mu_E, lambda_E)


MATERIALS = {"neo-hookean": neo_hookean, "linear": linear_elastic}


def _contracting_W(A, p):
    """Neo-Hookean of the elastic part A g⁻¹ of A = (A g⁻¹)(g I): an isotropic active strain g (< 1:
    the network wants to shrink), per reference volume g^n W(A/g)."""
    n = A.ufl_shape[0]
    return p.g**n * _neo_hookean_W(A / p.g, p)


def _check_contracting(parameters, dim=2):
    _check_moduli(parameters, dim)
    g = parameters["g"]
    check(is_real(g) and 0 < g <= 2, "g", "active strain must be in (0, 2]", g)


def contracting_neo_hookean(mu_E, lambda_E, g=1.0):
    """Neo-Hookean with an isotropic active strain ``g`` (its rest state scaled by g); ``g`` is a
    parameter, so ``HyperelasticForce.set_parameter("g", value)`` drives a contraction without
    recompiling.  g = 1 is the plain neo-Hookean material."""
    parameters = {"mu_E": float(mu_E), "lambda_E": float(lambda_E), "g": float(g)}
    _check_contracting(parameters)
    return Material("contracting-neo-hookean", _contracting_W, parameters, validate=_check_contracting)


def get_material(name, **parameters):
    if name not in MATERIALS:
        raise ParameterError("model", f"must be one of {', '.join(MATERIALS)}", name)
    return MATERIALS[name](**parameters)
