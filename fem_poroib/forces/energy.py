"""Forces on a network as UFL derivatives of its strain energy.

The network energy is (eqs. 19, 30)

    E[X] = ∫_Γ W(A) ds,    A = ∂X/∂s = I + ∇q,

and the nodal force (not force density) on node k is (eqs. 18, 31–32)

    F̃_k = −∂E/∂X_k,

which dolfinx assembles from ``−ufl.derivative(E, q, v)``: no stress is coded by hand.  The
force density is ``F_k = F̃_k / dA_k`` (eq. 33).  A material is its strain energy density
alone (:mod:`fem_poroib.forces.materials`).  For P1 elements A is constant on each cell, so
W(A) is too and the one-point quadrature rule used by default integrates any W(A) exactly.
"""

from types import SimpleNamespace

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from .. import compat
from ..errors import ParameterError, check, is_real

__all__ = ["EnergyForce", "HyperelasticForce"]


class EnergyForce:
    """Nodal forces ``F̃ = −∂E/∂X`` of a UFL energy ``E[q]`` on a :class:`~fem_poroib.structures.Network`.

    ``compute()`` assembles into a preallocated array and returns the owned nodal forces as an
    (n_owned, d) view.  The energy form itself is compiled only if ``energy()`` is called.
    """

    def __init__(self, network, energy_ufl):
        self.network = network
        self.acts_on = network
        self.energy_ufl = energy_ufl
        q = network.q
        self.force_ufl = -ufl.derivative(energy_ufl, q, ufl.TestFunction(network.V))
        self.force_form = compat.form(self.force_ufl)
        self._energy_form = None
        self._stiffness_form = None
        self._curvature = None  # (direction Function, compiled v·(d²E/dq²)·v), made on first use
        self._work = fem.Function(network.V)
        self._array = self._work.x.array
        d = network.dim
        self._owned = self._array[: network.n_owned * d].reshape(-1, d)
        self._parallel = network.comm.size > 1

    def compute(self):
        """Nodal forces on the owned nodes, (n_owned, d); valid until the next call."""
        self._array[:] = 0.0
        compat.assemble_vector_into(self._array, self.force_form)
        if self._parallel:
            compat.scatter_reverse_add(self._work.x)
        return self._owned

    @property
    def latest(self):
        """The owned nodal forces of the last ``compute()`` (the same buffer it returned)."""
        return self._owned

    def stiffness_form(self):
        """The energy's Hessian d²E/dq² as a compiled bilinear form (compiled on first use only)."""
        if self._stiffness_form is None:
            du = ufl.TrialFunction(self.network.V)
            self._stiffness_form = compat.form(-ufl.derivative(self.force_ufl, self.network.q, du))
        return self._stiffness_form

    def second_variation(self, direction):
        """vᵀ (d²E/dq²) v for a direction v of the owned nodes, (n_owned, d) (collective).

        The energy's curvature d²/dt² E[q + t v] at t = 0 along the straight line through the
        current state, assembled from the second UFL derivative of the energy in the direction v
        (one scalar form, compiled on first use; no matrix is built).
        """
        if self._curvature is None:
            v = fem.Function(self.network.V)
            q = self.network.q
            self._curvature = v, compat.form(ufl.derivative(ufl.derivative(self.energy_ufl, q, v), q, v))
        v, curvature_form = self._curvature
        net = self.network
        v.x.array[: net.n_owned * net.dim] = np.asarray(direction, dtype=float).reshape(-1)
        v.x.scatter_forward()
        local = fem.assemble_scalar(curvature_form)
        return net.comm.allreduce(local, op=MPI.SUM)

    def fingerprint(self):
        """What fixes this force's meaning (compared when a run restarts): the energy form's UFL signature."""
        return {"energy": self.energy_ufl.signature()}

    def energy(self):
        """Total elastic energy E (collective)."""
        if self._energy_form is None:
            self._energy_form = compat.form(self.energy_ufl)
        local = fem.assemble_scalar(self._energy_form)
        return self.network.comm.allreduce(local, op=MPI.SUM)


class HyperelasticForce(EnergyForce):
    """The forces of a hyperelastic :class:`Material`: E = ∫_Γ W(A) ds (eq. 30)."""

    def __init__(self, network, material, quadrature_degree=1):
        check(quadrature_degree >= 0, "quadrature_degree", "must be >= 0", quadrature_degree)
        self.material = material
        self._values = dict(material.parameters)
        if material.validate is not None:
            material.validate(self._values, network.dim)
        msh = network.mesh
        self.constants = {k: fem.Constant(msh, PETSc.ScalarType(v)) for k, v in material.parameters.items()}
        A = ufl.Identity(network.dim) + ufl.grad(network.q)
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": quadrature_degree})
        if material.takes_parameters:
            W = material.W(A, SimpleNamespace(**self.constants))
        else:  # W(A): a density without named parameters
            W = material.W(A)
        super().__init__(network, W * dx)

    def fingerprint(self):
        return {"material": self.material.name, **self._values}

    def set_parameter(self, name, value):
        """Change a parameter's value (checked like the material's own; no recompilation)."""
        if name not in self.constants:
            raise ParameterError("name", f"material {self.material.name!r} has parameters {sorted(self.constants)}", name)
        check(is_real(value), name, "must be a finite number", value)
        values = dict(self._values, **{name: float(value)})
        if self.material.validate is not None:
            self.material.validate(values, self.network.dim)
        self._values = values
        self.constants[name].value = value

