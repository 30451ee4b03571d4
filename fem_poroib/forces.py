"""Forces on the network: hyperelastic forces as UFL derivatives of a strain energy.

The network energy is (eqs. 19, 30)

    E[X] = ∫_Γ W(A) ds,    A = ∂X/∂s = I + ∇q,

and the nodal force (not force density) on node k is (eqs. 18, 31–32)

    F̃_k = −∂E/∂X_k,

which dolfinx assembles from ``−ufl.derivative(E, q, v)``: no stress is coded by hand.  The
force density is ``F_k = F̃_k / dA_k`` (eq. 33).  A material is its strain energy density
alone: any callable ``W(A, p)`` returning a UFL expression works, with ``p`` a namespace of
its named parameters (held as ``fem.Constant`` so that changing a value does not recompile).

Built in (n = spatial dimension):

* compressible neo-Hookean (eq. 20):
  W = μ_E/2 (tr(A Aᵀ)/J^{2/n} − n) + κ_E/2 (J − 1)²,  κ_E = 2μ_E/n + λ_E,  J = det A;
* linear elasticity (eq. 21): W = μ_E tr(E²) + λ_E/2 tr(E)²,  E = (A + Aᵀ)/2 − I.

For P1 elements A is constant on each cell, so W(A) is too and the one-point quadrature
rule used by default integrates any W(A) exactly.
"""

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Callable

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from . import compat
from .errors import ParameterError, check

__all__ = ["Material", "neo_hookean", "linear_elastic", "MATERIALS", "get_material", "HyperelasticForce"]


@dataclass(frozen=True)
class Material:
    """A hyperelastic material: a strain energy density ``W(A, p)`` and its named parameters ``p``."""

    name: str
    W: Callable
    parameters: dict = field(default_factory=dict)

    def __post_init__(self):
        for key, value in self.parameters.items():
            check(np.isfinite(value), key, "must be a finite number", value)


def _neo_hookean_W(A, p):
    n = A.ufl_shape[0]
    J = ufl.det(A)
    kappa = 2 * p.mu_E / n + p.lambda_E
    return p.mu_E / 2 * (ufl.tr(A * A.T) / J ** (2 / n) - n) + kappa / 2 * (J - 1) ** 2


def _linear_W(A, p):
    n = A.ufl_shape[0]
    E = ufl.sym(A) - ufl.Identity(n)
    return p.mu_E * ufl.tr(E * E) + p.lambda_E / 2 * ufl.tr(E) ** 2


def _check_moduli(mu_E, lambda_E, dim=2):
    check(mu_E > 0, "mu_E", "elastic shear modulus must be > 0", mu_E)
    # Strong ellipticity / positive bulk modulus of the linearised material: κ_E = 2μ_E/n + λ_E > 0.
    check(2 * mu_E / dim + lambda_E > 0, "lambda_E", f"must be > -2*mu_E/{dim} (positive bulk modulus)", lambda_E)


def neo_hookean(mu_E, lambda_E):
    """Compressible neo-Hookean material of eq. (20)."""
    _check_moduli(mu_E, lambda_E)
    return Material("neo-hookean", _neo_hookean_W, {"mu_E": float(mu_E), "lambda_E": float(lambda_E)})


def linear_elastic(mu_E, lambda_E):
    """Linear elasticity of eq. (21) (not frame invariant: see the paper's Appendix B)."""
    _check_moduli(mu_E, lambda_E)
    return Material("linear", _linear_W, {"mu_E": float(mu_E), "lambda_E": float(lambda_E)})


MATERIALS = {"neo-hookean": neo_hookean, "linear": linear_elastic}


def get_material(name, **parameters):
    if name not in MATERIALS:
        raise ParameterError("model", f"must be one of {', '.join(MATERIALS)}", name)
    return MATERIALS[name](**parameters)


class HyperelasticForce:
    """Nodal forces ``F̃ = −∂E/∂X`` of a material on a :class:`~fem_poroib.structures.Network`.

    ``compute()`` assembles into a preallocated array and returns the owned nodal forces as an
    (n_owned, d) view.  The energy form is compiled only if ``energy()`` is called.
    """

    def __init__(self, network, material, quadrature_degree=1):
        check(quadrature_degree >= 0, "quadrature_degree", "must be >= 0", quadrature_degree)
        self.network = network
        self.material = material
        msh = network.mesh
        self.constants = {k: fem.Constant(msh, PETSc.ScalarType(v)) for k, v in material.parameters.items()}
        p = SimpleNamespace(**self.constants)
        q = network.q
        A = ufl.Identity(network.dim) + ufl.grad(q)
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": quadrature_degree})
        self.energy_ufl = material.W(A, p) * dx
        self.force_form = compat.form(-ufl.derivative(self.energy_ufl, q, ufl.TestFunction(network.V)))
        self._energy_form = None
        self._work = fem.Function(network.V)
        self._array = self._work.x.array
        d = network.dim
        self._owned = self._array[: network.n_owned * d].reshape(-1, d)
        self._parallel = network.comm.size > 1

    def set_parameter(self, name, value):
        self.constants[name].value = value

    def compute(self):
        """Nodal forces on the owned nodes, (n_owned, d); valid until the next call."""
        self._array[:] = 0.0
        compat.assemble_vector_into(self._array, self.force_form)
        if self._parallel:
            compat.scatter_reverse_add(self._work.x)
        return self._owned

    def energy(self):
        """Total elastic energy E (collective)."""
        if self._energy_form is None:
            self._energy_form = compat.form(self.energy_ufl)
        local = fem.assemble_scalar(self._energy_form)
        return self.network.comm.allreduce(local, op=MPI.SUM)
