"""Forces on the network: hyperelastic forces as UFL derivatives of a strain energy.

The network energy is (eqs. 19, 30)

    E[X] = ∫_Γ W(A) ds,    A = ∂X/∂s = I + ∇q,

and the nodal force (not force density) on node k is (eqs. 18, 31–32)

    F̃_k = −∂E/∂X_k,

which dolfinx assembles from ``−ufl.derivative(E, q, v)``: no stress is coded by hand.  The
force density is ``F_k = F̃_k / dA_k`` (eq. 33).  A material is its strain energy density
alone: any callable ``W(A, p)`` returning a UFL expression works, with ``p`` a namespace of
its named parameters (held as ``fem.Constant`` so that changing a value does not recompile);
a ``W(A)`` of one argument is called so and may have no parameters.

Built in (n = spatial dimension):

* compressible neo-Hookean (eq. 20):
  W = μ_E/2 (tr(A Aᵀ)/J^{2/n} − n) + κ_E/2 (J − 1)²,  κ_E = 2μ_E/n + λ_E,  J = det A;
* linear elasticity (eq. 21): W = μ_E tr(E²) + λ_E/2 tr(E)²,  E = (A + Aᵀ)/2 − I.

For P1 elements A is constant on each cell, so W(A) is too and the one-point quadrature
rule used by default integrates any W(A) exactly.
"""

import inspect
import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Callable

import numba
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from . import compat, meshes
from .errors import ParameterError, check, is_real

__all__ = ["Material", "neo_hookean", "linear_elastic", "contracting_neo_hookean", "MATERIALS", "get_material", "EnergyForce",
           "HyperelasticForce", "SpringForce", "ELASTICITY_MODELS", "elastic_force", "network_links",
           "ActiveContraction", "CurveTension", "Links"]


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


class SpringForce(EnergyForce):
    """The lattice-spring network of Sec. 2.2 on the mesh edges, as an energy assembled by dolfinx.

    Link energy (eq. 22) e_ij = (k_ij d_ij / 2) ((|X_i − X_j| − d_ij)/d_ij)², total E = Σ_links e_ij
    (eq. 24), stiffness k_ij = 8λ_E/(3 d_ij) (dA_i + dA_j)/2 (eq. 28), d_ij the reference edge length,
    dA the nodal areas of eq. (27).  Each link is split among the cells that contain it (one on the
    boundary, two inside), so on cell T with edges m the energy density is the constant

        W_T = Σ_m k_m (|A E_m| − d_m)² / (2 d_m n_m |T|),   E_m = reference edge vector,

    (A E_m is the current edge vector), held in a DG0 coefficient, and ∫ W_T dx = Σ_links e_ij.  The
    forces −∂E/∂X are then eq. (26) summed over links (eq. 25), assembled in parallel like any energy.
    The model represents only λ_E = μ_E (Appendix A).
    """

    def __init__(self, network, lambda_E, mu_E=None):
        mu_E = lambda_E if mu_E is None else mu_E
        check(lambda_E > 0, "lambda_E", "spring model modulus must be > 0", lambda_E)
        if abs(mu_E - lambda_E) > 1e-12 * abs(lambda_E):
            raise ParameterError(
                "mu_E", f"the spring model represents only mu_E = lambda_E = {lambda_E} (a lattice of "
                "central springs has a fixed Poisson ratio, paper App. A); use an energy model "
                "(neo-hookean or linear) for mu_E != lambda_E", mu_E)
        check(network.dim == 2, "dim", "the spring model is implemented for 2-D triangle meshes", network.dim)
        self.lambda_E = float(lambda_E)
        msh = network.mesh
        links = self.cell_links(network)
        W = fem.Function(compat.function_space(msh, "DG", 0, 12))
        dg_dofs = compat.cell_dofs(W.function_space)[:, 0]
        data = W.x.array.reshape(-1, 12)
        data[dg_dofs, :6] = links["E"].reshape(-1, 6)
        data[dg_dofs, 6:9] = links["k"] / (2 * links["d"] * links["n"] * links["area"][:, None])
        data[dg_dofs, 9:12] = links["d"]
        A = ufl.Identity(2) + ufl.grad(network.q)
        density = 0
        for m in range(3):
            AE = A * ufl.as_vector([W[2 * m], W[2 * m + 1]])
            density += W[6 + m] * (ufl.sqrt(ufl.dot(AE, AE)) - W[9 + m]) ** 2
        self.coefficients = W
        super().__init__(network, density * ufl.dx(domain=msh, metadata={"quadrature_degree": 1}))
        # The same forces by eq. (26) over the owned cells' edges, compiled: 5-10x faster than the
        # assembly of the energy's derivative, which stays the definition (and is what the tests
        # compare this with, to rounding).
        nc = len(network.cells)
        ends, first, share = owned_links(network, links)
        self._ends = np.ascontiguousarray(ends[first], dtype=np.int64)
        self._d = np.ascontiguousarray(links["d"][:nc].ravel()[first])
        self._kn = np.ascontiguousarray(links["k"][:nc].ravel()[first] * share)
        self._x_local = network.s_local
        self._q_local = network.q_local
        self._F_local = self._array.reshape(-1, network.dim)

    def compute(self):
        """Nodal forces on the owned nodes, (n_owned, 2): eq. (26) summed over links (eq. 25)."""
        _spring_forces(self._x_local, self._q_local, self._ends, self._d, self._kn, self._F_local)
        if self._parallel:
            compat.scatter_reverse_add(self._work.x)
        return self._owned

    def compute_from_energy(self):
        """The same forces assembled from −∂E/∂X of the UFL link energy (the definition)."""
        return super().compute()

    def cell_links(self, network):
        """Per local cell and edge m: node pair, reference edge vector, d, n, area, and the stiffness k (eq. 28)."""
        links = network_links(network)
        ends, d, dA = links["ends"], links["d"], network.dA_local
        links["k"] = 8 * self.lambda_E / (3 * d) * (dA[ends[:, :, 0]] + dA[ends[:, :, 1]]) / 2
        return links


def network_links(network):
    """The links (mesh edges) of a 2-D network, per local cell and edge m (opposite vertex m).

    ``ends`` (nc, 3, 2) local node pairs, ``E`` reference edge vectors, ``d`` reference lengths,
    ``n`` how many cells of the whole mesh share the edge (1 on the boundary, 2 inside; counted on
    input node numbers gathered from all ranks, so partition boundaries count right) and ``area``
    the cells' reference areas.  A quantity summed over the owned cells' edges with weight 1/n
    counts every link of the mesh once (collective).
    """
    cells = compat.cell_dofs(network.V)
    s = network.s_local
    ends = np.stack([cells[:, [1, 2]], cells[:, [2, 0]], cells[:, [0, 1]]], axis=1)  # (nc, 3, 2)
    E = s[ends[:, :, 1]] - s[ends[:, :, 0]]
    d = np.linalg.norm(E, axis=2)
    gid = network.global_ids_local[ends]
    keys = np.minimum(gid[..., 0], gid[..., 1]) * network.n_global + np.maximum(gid[..., 0], gid[..., 1])
    owned = keys[: len(network.cells)].ravel()
    every, counts = np.unique(np.concatenate(network.comm.allgather(owned)), return_counts=True)
    n = counts[np.searchsorted(every, keys)].astype(float)
    area = np.abs(meshes.signed_volumes(s, cells)) / 2
    return {"ends": ends, "E": E, "d": d, "n": n, "area": area}


def owned_links(network, links):
    """Each edge of this rank's owned cells once: (cell-edge node pairs, index of each edge's first
    entry, its share = owned cells here holding it / cells of the mesh holding it).  The shares of
    an edge sum to one over the ranks, so a sum over these links counts every mesh link once."""
    nc = len(network.cells)
    ends = links["ends"][:nc].reshape(-1, 2)
    gid = network.global_ids_local[ends]
    keys = np.minimum(gid[:, 0], gid[:, 1]) * network.n_global + np.maximum(gid[:, 0], gid[:, 1])
    _, first, here = np.unique(keys, return_index=True, return_counts=True)
    return ends, first, here / links["n"][:nc].ravel()[first]


ELASTICITY_MODELS = ("neo-hookean", "linear", "spring")


def elastic_force(model, network, mu_E, lambda_E):
    """The network's elastic force for a model name: an energy material (``neo-hookean``, ``linear``)
    or the lattice-spring network (``spring``, which requires λ_E = μ_E)."""
    if model == "spring":
        return SpringForce(network, lambda_E, mu_E)
    if model not in MATERIALS:
        raise ParameterError("model", f"must be one of {', '.join(ELASTICITY_MODELS)}", model)
    return HyperelasticForce(network, get_material(model, mu_E=mu_E, lambda_E=lambda_E))


@numba.njit(cache=True)
def _spring_forces(s, q, ends, d, kn, F):
    """F = Σ_links −k/n (|v| − d)/d v/|v| on each end (eq. 26), v = X_i − X_j; F zeroed first."""
    F[:] = 0.0
    for e in range(ends.shape[0]):
        i = ends[e, 0]
        j = ends[e, 1]
        vx = s[i, 0] + q[i, 0] - s[j, 0] - q[j, 0]
        vy = s[i, 1] + q[i, 1] - s[j, 1] - q[j, 1]
        length = np.sqrt(vx * vx + vy * vy)
        c = -kn[e] * (length - d[e]) / (d[e] * length)
        F[i, 0] += c * vx
        F[i, 1] += c * vy
        F[j, 0] -= c * vx
        F[j, 1] -= c * vy


class ActiveContraction:
    """Active contraction of the network's links (paper eq. 68): a travelling wave of tension.

    Every link ij of the mesh (an edge) pulls its two ends together with the tension

        f_ij(t) = (A/2) (cos(κ x̄_ij − ω t) |v̂_ij · ŷ| + 1)   (0 <= f_ij <= A),

    x̄_ij the reference longitudinal coordinate of the link's midpoint, v̂_ij the link's current
    unit vector, ŷ the lateral direction, κ = 2π/wavelength, ω = 2π/period.  The nodal forces
    are F̃_i += f_ij v̂_ij and F̃_j −= f_ij v̂_ij (v̂_ij from i to j): equal and opposite on
    the two ends, so the active forces sum to zero and only the substrate can move the cell.  They
    are −∂/∂X Σ f_ij ℓ_ij with the tensions held fixed (the work of a prescribed tension; the
    force is active, it has no energy).  A is a force (pN) per link, as Table 2's unit says.

    The paper writes (v̂_ij · ŷ), whose sign depends on which end of the link is called i; we
    take its magnitude, so that a link's tension does not depend on how its ends are numbered
    and lateral links (|v̂·ŷ| = 1) carry the full wave.
    """

    def __init__(self, network, A, wavelength, period, clock, axis=0):
        check(network.dim == 2, "active", "active contraction is implemented for 2-D networks", network.dim)
        for key, value in (("A", A), ("wavelength", wavelength), ("period", period)):
            check(is_real(value) and value > 0, f"active.{key}", "must be finite and > 0", value)
        self.network = network
        self.acts_on = network
        self.A = float(A)
        self.kappa = 2 * math.pi / float(wavelength)
        self.omega = 2 * math.pi / float(period)
        self.clock = clock
        links = network_links(network)
        ends, first, share = owned_links(network, links)
        self._ends = np.ascontiguousarray(ends[first], dtype=np.int64)
        self._w = np.ascontiguousarray(share)
        s = network.s_local
        self._xmid = np.ascontiguousarray(0.5 * (s[self._ends[:, 0], axis] + s[self._ends[:, 1], axis]))
        self._cos, self._sin = np.cos(self.kappa * self._xmid), np.sin(self.kappa * self._xmid)
        self._lateral = 1 - axis
        self._work = fem.Function(network.V)
        self._F_local = self._work.x.array.reshape(-1, 2)
        self._owned = self._F_local[: network.n_owned]
        self._parallel = network.comm.size > 1

    def tensions(self, t=None):
        """f_ij of the links of this rank's owned cells (each once)."""
        t = self.clock.t if t is None else t
        X = self.network.s_local + self.network.q_local
        v = X[self._ends[:, 1]] - X[self._ends[:, 0]]
        lateral = np.abs(v[:, self._lateral]) / np.linalg.norm(v, axis=1)
        return 0.5 * self.A * (np.cos(self.kappa * self._xmid - self.omega * t) * lateral + 1.0)

    def compute(self):
        """Nodal forces on the owned nodes, (n_owned, 2), at the clock's time."""
        phase = self.omega * self.clock.t
        _active_forces(self.network.s_local, self.network.q_local, self._ends, self._w, self._cos, self._sin,
                       0.5 * self.A, math.cos(phase), math.sin(phase), self._lateral, self._F_local)
        if self._parallel:
            compat.scatter_reverse_add(self._work.x)
        return self._owned

    def work(self, tensions):
        """Σ f_ij ℓ_ij for given (frozen) tensions: its −gradient is :meth:`compute` (collective)."""
        X = self.network.s_local + self.network.q_local
        lengths = np.linalg.norm(X[self._ends[:, 1]] - X[self._ends[:, 0]], axis=1)
        return self.network.comm.allreduce(float(np.sum(self._w * tensions * lengths)), op=MPI.SUM)


@numba.njit(cache=True)
def _active_forces(s, q, ends, w, cos_kx, sin_kx, half_A, cos_wt, sin_wt, lateral, F):
    """F_i += f v̂, F_j −= f v̂ over the links, f = w (A/2)(cos(κ x̄ − ωt)|v̂_lateral| + 1); F zeroed first.

    cos(κ x̄ − ωt) = cos κx̄ cos ωt + sin κx̄ sin ωt, with cos κx̄ and sin κx̄ computed once."""
    F[:] = 0.0
    for e in range(ends.shape[0]):
        i = ends[e, 0]
        j = ends[e, 1]
        vx = s[j, 0] + q[j, 0] - s[i, 0] - q[i, 0]
        vy = s[j, 1] + q[j, 1] - s[i, 1] - q[i, 1]
        length = np.sqrt(vx * vx + vy * vy)
        ux = vx / length
        uy = vy / length
        wave = cos_kx[e] * cos_wt + sin_kx[e] * sin_wt
        f = w[e] * half_A * (wave * abs(uy if lateral == 1 else ux) + 1.0)
        F[i, 0] += f * ux
        F[i, 1] += f * uy
        F[j, 0] -= f * ux
        F[j, 1] -= f * uy


@numba.njit(cache=True)
def _link_forces(Xa, Xb, ia, ib, kw, Fa, Fb):
    """Fa[ia] += kw (Xb[ib] − Xa[ia]), Fb[ib] −= the same, link by link in order; Fa, Fb zeroed first."""
    Fa[:] = 0.0
    Fb[:] = 0.0
    for j in range(ia.shape[0]):
        i, m = ia[j], ib[j]
        fx = kw[j] * (Xb[m, 0] - Xa[i, 0])
        fy = kw[j] * (Xb[m, 1] - Xa[i, 1])
        Fa[i, 0] += fx
        Fa[i, 1] += fy
        Fb[m, 0] -= fx
        Fb[m, 1] -= fy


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


class Links:
    """Hookean links of zero rest length between points of two structures (eq. 53), balanced by eq. 60.

    Link j joins point ``ia[j]`` of structure ``a`` to point ``ib[j]`` of ``b``.  ``k`` is the
    stiffness of the force density on side a, F_a = k (X_b − X_a); the nodal force on a is
    F̃_a = k w_a (X_b − X_a) (w_a the point's quadrature weight) and the one on b is −F̃_a, so the
    two spread forces cancel exactly (eq. 60) whatever the two sides' weights: the density on b is
    k (w_a/w_b) (X_a − X_b).

    A side is a :class:`~fem_poroib.structures.Curve` (indices are curve points, held on every
    rank) or a :class:`~fem_poroib.structures.Network` (indices are input-mesh node numbers).  With
    a network side each rank handles the links whose network node it owns, and the curve side's
    forces are summed over the ranks, so every rank holds the same curve forces (collective).
    """

    def __init__(self, a, ia, b, ib, k):
        from .structures import Curve, Network

        check(is_real(k) and k >= 0, "k", "link stiffness must be finite and >= 0", k)
        ia, ib = np.asarray(ia, dtype=np.int64), np.asarray(ib, dtype=np.int64)
        if ia.shape != ib.shape or ia.ndim != 1:
            raise ParameterError("links", "the two index lists must have the same length", (ia.shape, ib.shape))
        if isinstance(a, Network) and isinstance(b, Network):
            raise ParameterError("links", "links between two networks are not supported", None)
        self.a, self.b, self.k = a, b, float(k)
        self.network = a if isinstance(a, Network) else b if isinstance(b, Network) else None
        keep = np.ones(ia.size, dtype=bool)
        self._local = {}
        for side, idx in (("a", ia), ("b", ib)):
            struct = a if side == "a" else b
            if isinstance(struct, Network):  # input node numbers -> this rank's owned nodes
                local = np.zeros(idx.size, dtype=np.int64)
                mine = np.zeros(idx.size, dtype=bool)
                if struct.n_owned:
                    order = np.argsort(struct.global_ids)
                    pos = np.minimum(np.searchsorted(struct.global_ids, idx, sorter=order), struct.n_owned - 1)
                    local = order[pos]
                    mine = struct.global_ids[local] == idx
                found = struct.comm.allreduce(int(mine.sum()))
                check(found == idx.size, "links", f"network node numbers must be in 0..{struct.n_global - 1}")
                keep &= mine
                self._local[side] = local
            elif isinstance(struct, Curve):
                check(bool(np.all((idx >= 0) & (idx < struct.n))), "links", f"curve point indices in 0..{struct.n - 1}")
                self._local[side] = idx
            else:
                raise ParameterError("links", "sides must be curves or networks", type(struct).__name__)
        self.n_links = ia.size
        self._keep = keep
        self.ia, self.ib = self._local["a"][keep], self._local["b"][keep]
        wa = a.ds if isinstance(a, Curve) else a.dA
        self._kw = np.ascontiguousarray(self.k * wa[self.ia])
        self.ia, self.ib = np.ascontiguousarray(self.ia), np.ascontiguousarray(self.ib)
        self._out = None

    def _positions(self, struct):
        return struct.X if hasattr(struct, "seg0") else struct.s + struct.q_owned

    def compute(self):
        """Nodal forces {structure: array}: (M, 2) for a curve (every rank), (n_owned, d) for a network."""
        if self._out is None:
            self._Xa = np.empty((self._n(self.a), 2))
            self._Xb = np.empty((self._n(self.b), 2))
            self._out = {self.a: np.empty((self._n(self.a), 2)), self.b: np.empty((self._n(self.b), 2))}
        Fa, Fb = self._out[self.a], self._out[self.b]
        _link_forces(self.a.positions_into(self._Xa), self.b.positions_into(self._Xb), self.ia, self.ib, self._kw,
                     Fa, Fb)
        if self.network is not None and self.network.comm.size > 1:
            for struct, F in ((self.a, Fa), (self.b, Fb)):
                if struct is not self.network:
                    self.network.comm.Allreduce(MPI.IN_PLACE, F, op=MPI.SUM)  # curve forces from every rank's links
        return self._out

    @staticmethod
    def _n(struct):
        return struct.n if hasattr(struct, "seg0") else struct.n_owned

    def energy(self):
        """Σ_links (k w_a / 2) |X_a − X_b|² (collective with a network side)."""
        Xa, Xb = self._positions(self.a), self._positions(self.b)
        e = 0.5 * float(np.sum(self._kw * np.sum((Xb[self.ib] - Xa[self.ia]) ** 2, axis=1)))
        return self.network.comm.allreduce(e, op=MPI.SUM) if self.network is not None else e
