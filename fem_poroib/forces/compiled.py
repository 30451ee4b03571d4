"""The force and Hessian of a hyperelastic material from its UFL W through FFCx's pointwise ∂W/∂A.

For P1 simplices the deformation gradient A = I + ∇q is constant on each cell K, so the nodal
forces and the energy's Hessian are (φ_a the hat functions, ∇φ_a their fixed reference gradients)

    F̃_a = −|K| P(A_K) ∇φ_a,                     P = ∂W/∂A,
    ∂²E/∂q_a,i ∂q_b,k = |K| C_ijkl(A_K) ∂_jφ_a ∂_lφ_b,   C = ∂²W/∂A²,

summed over the cells.  The material is still its UFL density alone: P and C are ``ufl.diff`` of
W(A) with respect to A, a ``ufl.variable`` standing for one cellwise value, compiled once by FFCx
(a dolfinx Expression of a DG0 field).  A loop compiled by numba runs over the owned cells with the
dof map, ∇φ_a and |K| prepared once: it forms A_K, calls the FFCx kernel through its address with
the material's current ``fem.Constant`` values (so changing a parameter recompiles nothing), and
scatters into the preallocated arrays.  Ghost contributions are left in the ghost entries, as
dolfinx's own assembly leaves them, for the caller's reverse scatter.

A surface (triangles in 3-D) takes the same path with A the 3×2 map of its reference tangent plane
onto the current one (:class:`SurfaceCells`): A = Σ_a x_a ⊗ g_a, x_a = s_a + q_a the current node
positions and g_a the hat functions' gradients in an orthonormal frame (t₁, t₂) of the reference
triangle, so that A = T + Σ_a q_a ⊗ g_a with T = [t₁ t₂].  The formulas above hold with these g_a
and the triangle's area; P = ∂W/∂A is 3×2 and C = ∂²W/∂A² is 3×2×3×2.

A density whose UFL expression holds anything besides A and constants (a Function, the spatial
coordinate, ...) is not pointwise in A: :class:`NotPointwise` says why, and the force falls back to
dolfinx's assembly of the whole form.  A mask of the cells (``cells``) keeps the others out of
the loops: the energy is then the integral over the kept cells alone.
"""

import numba
import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc
from ufl.corealg.traversal import traverse_unique_terminals

from .. import compat
from ..compiling import compiling

__all__ = ["NotPointwise", "PointwiseMaterial", "SimplexCells", "SurfaceCells", "cell_kinematics", "deformation_2d",
           "scatter_2d", "deformation_3d", "scatter_3d", "deformation_surface", "scatter_surface"]


class NotPointwise(ValueError):
    """The density's expression is not a function of A and constants alone (the reason is the message)."""


def _reference_gradients(s, cells, d):
    """∇φ_a of every cell, (n, d+1, d), and its measure |K|, (n,), from the reference positions ``s``."""
    X = s[cells][:, :, :d]
    edges = np.transpose(X[:, 1:, :] - X[:, :1, :], (0, 2, 1))  # columns: vertex k − vertex 0
    inverse = np.linalg.inv(edges)
    hat = np.vstack([-np.ones(d), np.eye(d)])  # reference gradients of the d+1 hat functions
    grads = np.ascontiguousarray(np.einsum("ak,ckj->caj", hat, inverse))
    volume = np.abs(np.linalg.det(edges)) / (2.0 if d == 2 else 6.0)
    return grads, np.ascontiguousarray(volume)


def _tangent_gradients(s, cells):
    """Per triangle of a surface: ∇φ_a in its reference tangent frame, (n, 3, 2), the frame T = [t₁ t₂]
    (the columns t₁ along the edge from vertex 0 to vertex 1, t₂ = n × t₁), (n, 3, 2), and its area, (n,)."""
    X = s[cells]
    e1, e2 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]
    normal = np.cross(e1, e2)
    twice_area = np.linalg.norm(normal, axis=1)
    length = np.linalg.norm(e1, axis=1)
    t1 = e1 / length[:, None]
    t2 = np.cross(normal / twice_area[:, None], t1)
    frame = np.ascontiguousarray(np.stack([t1, t2], axis=2))
    edges = np.zeros((len(cells), 2, 2))  # the edges' coordinates in the frame (columns, as in 2-D)
    edges[:, 0, 0], edges[:, 0, 1] = length, np.sum(t1 * e2, axis=1)
    edges[:, 1, 1] = twice_area / length
    hat = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    grads = np.ascontiguousarray(np.einsum("ak,ckj->caj", hat, np.linalg.inv(edges)))
    return grads, frame, np.ascontiguousarray(twice_area / 2)


class SimplexCells:
    """A network's cells, P1 simplices of dimension d in d-D: A = I + ∇q, d×d."""

    def __init__(self, d):
        self.dofs = self.tdim = d  # values per node; the dimension of the reference cell
        self.shape = (d, d)
        self.name = f"{d}-D"
        self.force_loop, self.hessian_loop = _FORCE_LOOPS[d], _HESSIAN_LOOPS[d]

    def geometry(self, s, cells):
        """The loops' per-cell arrays after ``cells``: ∇φ_a and |K|."""
        return _reference_gradients(s, cells, self.dofs)


class SurfaceCells:
    """A surface's cells, triangles in 3-D: A = T + Σ_a q_a ⊗ g_a, 3×2 (the module docstring)."""

    dofs, tdim, shape, name = 3, 2, (3, 2), "surface"

    def __init__(self):
        self.force_loop, self.hessian_loop = _forces_surface, _hessian_surface

    def geometry(self, s, cells):
        """The loops' per-cell arrays after ``cells``: g_a, the frame T and the area."""
        return _tangent_gradients(s, cells)


def cell_kinematics(msh):
    """The cells of a mesh as the compiled loops take them: :class:`SimplexCells` or :class:`SurfaceCells`
    (:class:`NotPointwise` for any other mesh)."""
    tdim, gdim = msh.topology.dim, msh.geometry.dim
    if tdim == gdim and gdim in (2, 3):
        return SimplexCells(gdim)
    if (tdim, gdim) == (2, 3):
        return SurfaceCells()
    raise NotPointwise(f"no compiled loop for cells of dimension {tdim} in {gdim}-D")


def _vanishing_constants(expr, names):
    """Names (``names``: constant → name, else UFL's) of the constants of ``expr`` that its evaluated
    derivatives no longer contain."""
    from ufl.algorithms.apply_algebra_lowering import apply_algebra_lowering
    from ufl.algorithms.apply_derivatives import apply_derivatives

    before = ufl.algorithms.analysis.extract_constants(expr)
    after = set(ufl.algorithms.analysis.extract_constants(apply_derivatives(apply_algebra_lowering(expr))))
    return [names.get(c, str(c)) for c in before if c not in after]


def _foreign_terminals(expr, allowed):
    """Names of what ``expr`` depends on besides the coefficient ``allowed`` and constants."""
    found = set()
    for node in traverse_unique_terminals(expr):
        if isinstance(node, ufl.classes.Coefficient) and node is not allowed:
            found.add(f"coefficient {node}")
        elif isinstance(node, ufl.classes.Argument):
            found.add(f"argument {node}")
        elif isinstance(node, ufl.classes.GeometricQuantity):
            found.add(type(node).__name__)
    return sorted(found)


class _ConstantValues:
    """The current values of a kernel's ``fem.Constant`` list, packed into the one float64 array FFCx takes.

    dolfinx's ``Constant.value`` is a view of the constant's own storage (its setter copies into it):
    the views are taken once, and :meth:`pack` copies them into the packed array (a version whose
    ``value`` were a copy would have them read anew at every call).
    """

    def __init__(self, constants):
        self._constants = list(constants)
        self._views = [np.ravel(c.value) for c in self._constants]
        self._live = all(np.shares_memory(v, c.value) for v, c in zip(self._views, self._constants))
        self._packed = np.zeros(max(sum(v.size for v in self._views), 1))  # a kernel without constants gets one 0

    def pack(self):
        """The packed values, as they are now (the same array every call)."""
        if self._constants:
            views = self._views if self._live else [np.ravel(c.value) for c in self._constants]
            np.concatenate(views, out=self._packed)
        return self._packed


class PointwiseMaterial:
    """P(A) (and C(A) on first use) of a density ``W(A)``, compiled by FFCx; forces and Hessian by cells.

    ``density(A)`` returns the UFL W of a UFL matrix A (d×d on a network, 3×2 on a surface: the
    ``shape`` of :func:`cell_kinematics`); it may use ``fem.Constant`` values (read at every call;
    ``names`` maps them to the parameter names notices use).  ``cells``, a boolean mask over the rank's
    local cells (owned first, then ghosts), keeps the energy to the cells it marks (None: every cell).
    Raises :class:`NotPointwise` if W depends on anything else, or if a constant of W vanishes from P
    or C (FFCx 0.5 and 0.9 would then lay the kernel's constants out differently).
    """

    def __init__(self, network, density, names=None, label="a material", cells=None):
        msh = network.mesh
        kinematics = cell_kinematics(msh)
        self.dim = d = kinematics.dofs
        n_cells = msh.topology.index_map(msh.topology.dim).size_local  # owned cells, first in dolfinx's order
        owned = np.ascontiguousarray(compat.cell_dofs(network.V)[:n_cells], dtype=np.int32)
        if owned.shape[1] != kinematics.tdim + 1:
            raise NotPointwise(f"the cells are not P1 simplices of dimension {kinematics.tdim}")
        self._pattern_cells = owned  # the Hessian's pattern: every owned cell's, as dolfinx's form has it
        self.cells = owned if cells is None else np.ascontiguousarray(owned[np.asarray(cells)[:n_cells]])
        rows, cols = kinematics.shape
        self._field = compat.function_space(msh, "DG", 0, size=rows * cols)
        a = fem.Function(self._field)
        self._A = ufl.variable(ufl.as_matrix([[a[i * cols + j] for j in range(cols)] for i in range(rows)]))
        W = density(self._A)
        foreign = _foreign_terminals(W, a)
        if foreign:
            raise NotPointwise(f"W depends on {', '.join(foreign)}")
        self._P = ufl.diff(W, self._A)
        self._C = ufl.diff(self._P, self._A)
        for name, expr in (("∂W/∂A", self._P), ("∂²W/∂A²", self._C)):
            # FFCx lays out a kernel's constants from the expression before (0.9) or after (0.5) its
            # derivatives are applied: the same list either way unless differentiation removes one
            lost = _vanishing_constants(expr, names or {})
            if lost:
                raise NotPointwise(f"the parameter(s) {', '.join(lost)} of W vanish from {name}")
        self._P_values = _ConstantValues(ufl.algorithms.analysis.extract_constants(self._P))
        self.kinematics = kinematics
        self.label = label
        self._P_expression, self._P_kernel = compat.expression_kernel(self._P, kinematics.tdim,
                                                                      what=f"∂W/∂A of {label}")
        self._C_kernel = None
        geometry = kinematics.geometry(network.s_local, self.cells)  # ∇φ_a, (the surface's frame,) |K|
        self.grads, self.volume = geometry[0], geometry[-1]
        self._cell_data = (self.cells, *geometry)  # the loops' per-cell arguments, in their order
        self._n_dofs = network.n_local * d
        self._q = network.q.x.array  # owned + ghost entries: a view of the Function's storage, kept current
        self._csr = None
        self._shared = None
        self._scratch = None  # the loop's values for another matrix than the shared one
        # on no cell: compiled, not run
        with compiling(f"the {kinematics.name} force loop with numba", FORCE_LOOP_SECONDS):
            kinematics.force_loop(np.zeros(0), self._q, *self._no_cells(), self._P_kernel, self._P_values.pack())

    def _no_cells(self):
        """The loops' per-cell arguments for no cell (what compiles a loop without running it)."""
        return [array[:0] for array in self._cell_data]

    def add_forces(self, out):
        """Add F̃ = −∂E/∂q of the owned (kept) cells to ``out`` (the local dof array, owned + ghost entries)."""
        self.kinematics.force_loop(out, self._q, *self._cell_data, self._P_kernel, self._P_values.pack())

    # --- the Hessian --------------------------------------------------------------------------
    def _hessian_kernel(self):
        if self._C_kernel is None:
            self._C_values = _ConstantValues(ufl.algorithms.analysis.extract_constants(self._C))
            self._C_expression, self._C_kernel = compat.expression_kernel(self._C, self.kinematics.tdim,
                                                                          what=f"∂²W/∂A² of {self.label}")
            positions = self._structure()[2]
            with compiling(f"the {self.kinematics.name} Hessian loop with numba", HESSIAN_LOOP_SECONDS):  # on no cell
                self.kinematics.hessian_loop(np.zeros(0), positions[:0], self._q, *self._no_cells(), self._C_kernel,
                                             self._C_values.pack())
        return self._C_kernel

    def _structure(self):
        """The local CSR pattern (rows and columns: local dofs) of every owned cell, and where each kept
        cell's entries land in it."""
        if self._csr is None:
            indptr, indices = _csr_pattern(self._pattern_cells, self.dim, self._n_dofs)
            positions = _cell_positions(indptr, indices, self.cells, self.dim)
            self._csr = indptr, indices, positions, np.zeros(indices.size)
        return self._csr

    def create_matrix(self, comm):
        """On one rank, an AIJ matrix whose value array is the one the Hessian loop fills (nothing is
        copied at assembly); None on more ranks (the caller makes dolfinx's matrix instead)."""
        if comm.size > 1 or self._shared is not None:  # one matrix only shares the loop's value array
            return None
        indptr, indices, _, values = self._structure()
        n = self._n_dofs
        A = PETSc.Mat().createAIJWithArrays((n, n), (indptr.astype(PETSc.IntType), indices.astype(PETSc.IntType),
                                                     values), bsize=self.dim, comm=PETSc.COMM_SELF)
        # the block size as dolfinx's matrix has it (petsc4py 3.18 drops createAIJWithArrays' bsize), for the
        # solvers that group each node's d unknowns (MUMPS's time did not change beyond noise with it at
        # N = 256: 20.6 against 21.6 ms a back-substitution, benchmarks/implicit_cost.py)
        if A.getBlockSize() != self.dim:
            A.setBlockSizes(self.dim, self.dim)
        values[:] = np.arange(values.size)  # the value array must be PETSc's own, not a copy
        A.assemble()
        shared = np.array_equal(A.getValuesCSR()[2], values)
        values[:] = 0.0
        if not shared:
            A.destroy()
            return None
        self._shared = A
        return A

    def assemble_hessian(self, A):
        """Assemble d²E/dq² of the owned (kept) cells into ``A``: in place if ``A`` is this object's
        :meth:`create_matrix`, else (zeroed first) through local indices (the pattern of the Hessian
        form and its local-to-global map, as dolfinx makes it); ``A`` is assembled after."""
        kernel = self._hessian_kernel()
        indptr, indices, positions, values = self._structure()
        if A is not self._shared and self._shared is not None:  # not into the shared matrix's own storage
            if self._scratch is None:
                self._scratch = np.zeros_like(values)
            values = self._scratch
        values[:] = 0.0
        self.kinematics.hessian_loop(values, positions, self._q, *self._cell_data, kernel, self._C_values.pack())
        if A is not self._shared:
            A.zeroEntries()
            A.setValuesLocalCSR(indptr, indices, values, addv=PETSc.InsertMode.ADD_VALUES)
        A.assemble()
        return A


# --- the compiled loops ------------------------------------------------------------------------

_call = compat.tabulate_intrinsic()
FORCE_LOOP_SECONDS = "about 5 s"  # the first compilation of a loop: 4-5 s measured for a force loop,
HESSIAN_LOOP_SECONDS = "about 10 s"  # 9 s for a Hessian loop


# The gather of A = I + ∇q and the scatter of −|K| P ∇φ_a, per cell, shared with the floor loop of
# benchmarks/force_floor.py (which evaluates a hand-written P between them).  Written out per dimension:
# one loop over d, the nodes and the components measured 1.4 times slower in 2-D; the scatter reads the
# cell's nodes and gradients again (handing them over from the gather, across the kernel call, measured
# 8% slower).

@numba.njit(inline="always")
def deformation_2d(q, cells, grads, c, A):
    """A = I + ∇q of cell ``c`` of a 2-D P1 network, row-major into the 4 entries of ``A``."""
    n0, n1, n2 = cells[c, 0] * 2, cells[c, 1] * 2, cells[c, 2] * 2
    g00, g01, g10, g11, g20, g21 = grads[c, 0, 0], grads[c, 0, 1], grads[c, 1, 0], grads[c, 1, 1], \
        grads[c, 2, 0], grads[c, 2, 1]
    A[0] = 1.0 + q[n0] * g00 + q[n1] * g10 + q[n2] * g20
    A[1] = q[n0] * g01 + q[n1] * g11 + q[n2] * g21
    A[2] = q[n0 + 1] * g00 + q[n1 + 1] * g10 + q[n2 + 1] * g20
    A[3] = 1.0 + q[n0 + 1] * g01 + q[n1 + 1] * g11 + q[n2 + 1] * g21


@numba.njit(inline="always")
def scatter_2d(out, cells, grads, c, p):
    """out −= p ∇φ_a at the 3 nodes of cell ``c``: p = |K| P, 4 values row-major."""
    n0, n1, n2 = cells[c, 0] * 2, cells[c, 1] * 2, cells[c, 2] * 2
    g00, g01, g10, g11, g20, g21 = grads[c, 0, 0], grads[c, 0, 1], grads[c, 1, 0], grads[c, 1, 1], \
        grads[c, 2, 0], grads[c, 2, 1]
    p00, p01, p10, p11 = p
    out[n0] -= p00 * g00 + p01 * g01
    out[n0 + 1] -= p10 * g00 + p11 * g01
    out[n1] -= p00 * g10 + p01 * g11
    out[n1 + 1] -= p10 * g10 + p11 * g11
    out[n2] -= p00 * g20 + p01 * g21
    out[n2 + 1] -= p10 * g20 + p11 * g21


@numba.njit(inline="always")
def deformation_3d(q, cells, grads, c, A):
    """A = I + ∇q of cell ``c`` of a 3-D P1 network, row-major into the 9 entries of ``A``."""
    n0, n1, n2, n3 = cells[c, 0] * 3, cells[c, 1] * 3, cells[c, 2] * 3, cells[c, 3] * 3
    for i in range(3):
        q0, q1, q2, q3 = q[n0 + i], q[n1 + i], q[n2 + i], q[n3 + i]
        for j in range(3):
            A[3 * i + j] = (1.0 if i == j else 0.0) + q0 * grads[c, 0, j] + q1 * grads[c, 1, j] \
                + q2 * grads[c, 2, j] + q3 * grads[c, 3, j]


@numba.njit(inline="always")
def scatter_3d(out, cells, grads, c, p):
    """out −= p ∇φ_a at the 4 nodes of cell ``c``: p = |K| P, 9 values row-major."""
    p0, p1, p2, p3, p4, p5, p6, p7, p8 = p
    for a in range(4):
        n = cells[c, a] * 3
        ga0, ga1, ga2 = grads[c, a, 0], grads[c, a, 1], grads[c, a, 2]
        out[n] -= p0 * ga0 + p1 * ga1 + p2 * ga2
        out[n + 1] -= p3 * ga0 + p4 * ga1 + p5 * ga2
        out[n + 2] -= p6 * ga0 + p7 * ga1 + p8 * ga2


@numba.njit(cache=True)
def _forces_2d(out, q, cells, grads, volume, kernel, constants):
    A = np.zeros(4)
    P = np.zeros(4)
    coords = np.zeros(12)
    eli = np.zeros(2, np.int32)
    perm = np.zeros(2, np.uint8)
    for c in range(cells.shape[0]):
        deformation_2d(q, cells, grads, c, A)
        P[:] = 0.0
        _call(kernel, P, A, constants, coords, eli, perm)
        v = volume[c]
        scatter_2d(out, cells, grads, c, (v * P[0], v * P[1], v * P[2], v * P[3]))


@numba.njit(cache=True)
def _forces_3d(out, q, cells, grads, volume, kernel, constants):
    A = np.zeros(9)
    P = np.zeros(9)
    coords = np.zeros(12)
    eli = np.zeros(2, np.int32)
    perm = np.zeros(2, np.uint8)
    for c in range(cells.shape[0]):
        deformation_3d(q, cells, grads, c, A)
        P[:] = 0.0
        _call(kernel, P, A, constants, coords, eli, perm)
        v = volume[c]
        scatter_3d(out, cells, grads, c, (v * P[0], v * P[1], v * P[2], v * P[3], v * P[4], v * P[5], v * P[6],
                                          v * P[7], v * P[8]))


_FORCE_LOOPS = {2: _forces_2d, 3: _forces_3d}


@numba.njit(inline="always")
def deformation_surface(q, cells, grads, frame, c, A):
    """A = T + Σ_a q_a ⊗ g_a of triangle ``c`` of a surface (T its reference frame), row-major into the 6
    entries of ``A`` (3×2)."""
    n0, n1, n2 = cells[c, 0] * 3, cells[c, 1] * 3, cells[c, 2] * 3
    g00, g01, g10, g11, g20, g21 = grads[c, 0, 0], grads[c, 0, 1], grads[c, 1, 0], grads[c, 1, 1], \
        grads[c, 2, 0], grads[c, 2, 1]
    for i in range(3):
        q0, q1, q2 = q[n0 + i], q[n1 + i], q[n2 + i]
        A[2 * i] = frame[c, i, 0] + q0 * g00 + q1 * g10 + q2 * g20
        A[2 * i + 1] = frame[c, i, 1] + q0 * g01 + q1 * g11 + q2 * g21


@numba.njit(inline="always")
def scatter_surface(out, cells, grads, c, P, v):
    """out −= v P g_a at the 3 nodes of triangle ``c``: P 6 values row-major (3×2), v its area."""
    p0, p1, p2, p3, p4, p5 = v * P[0], v * P[1], v * P[2], v * P[3], v * P[4], v * P[5]
    for a in range(3):
        n = cells[c, a] * 3
        ga0, ga1 = grads[c, a, 0], grads[c, a, 1]
        out[n] -= p0 * ga0 + p1 * ga1
        out[n + 1] -= p2 * ga0 + p3 * ga1
        out[n + 2] -= p4 * ga0 + p5 * ga1


@numba.njit(cache=True)
def _forces_surface(out, q, cells, grads, frame, volume, kernel, constants):
    A = np.zeros(6)
    P = np.zeros(6)
    coords = np.zeros(12)
    eli = np.zeros(2, np.int32)
    perm = np.zeros(2, np.uint8)
    for c in range(cells.shape[0]):
        deformation_surface(q, cells, grads, frame, c, A)
        P[:] = 0.0
        _call(kernel, P, A, constants, coords, eli, perm)
        scatter_surface(out, cells, grads, c, P, volume[c])


@numba.njit(inline="always")
def _hessian_scratch(nv, d, t):
    """The Hessian loops' per-cell arrays for cells of ``nv`` nodes, ``d`` values a node, A of shape d×t."""
    return (np.zeros(d * t), np.zeros(d * t * d * t), np.zeros((nv, d, d, t)), np.zeros(nv * d * nv * d),
            np.zeros(12), np.zeros(2, np.int32), np.zeros(2, np.uint8))


@numba.njit(inline="always")
def _add_cell_hessian(values, positions, grads, v, c, C, T, K, nv, d, t):
    """values += v Σ_jl C_ijkl g_aj g_bl at cell ``c``'s entries (C = ∂²W/∂A², A of shape d×t: the
    callers' sizes are known when compiling)."""
    m = nv * d
    for a in range(nv):
        for i in range(d):
            for k in range(d):
                for l in range(t):
                    s = 0.0
                    for j in range(t):
                        s += C[((i * t + j) * d + k) * t + l] * grads[c, a, j]
                    T[a, i, k, l] = v * s  # T[a, i, k, l] = v Σ_j C_ijkl g_aj
    for r in range(m):  # K is symmetric (C_ijkl = C_klij): the upper triangle, mirrored
        a, i = r // d, r % d
        for e in range(r, m):
            b, k = e // d, e % d
            s = 0.0
            for l in range(t):
                s += T[a, i, k, l] * grads[c, b, l]
            K[r * m + e] = s
            K[e * m + r] = s
    for e in range(m * m):
        values[positions[c, e]] += K[e]


@numba.njit(inline="always")
def _hessian_body(values, positions, q, cells, grads, volume, kernel, constants, d):
    """The Hessian loop of a network for a dimension ``d`` known when compiling (inlined into the callers below)."""
    nv = d + 1
    A, C, T, K, coords, eli, perm = _hessian_scratch(nv, d, d)
    for c in range(cells.shape[0]):
        for i in range(d):
            for j in range(d):
                s = 1.0 if i == j else 0.0
                for a in range(nv):
                    s += q[cells[c, a] * d + i] * grads[c, a, j]
                A[i * d + j] = s
        C[:] = 0.0
        _call(kernel, C, A, constants, coords, eli, perm)
        _add_cell_hessian(values, positions, grads, volume[c], c, C, T, K, nv, d, d)


@numba.njit(cache=True)
def _hessian_2d(values, positions, q, cells, grads, volume, kernel, constants):
    _hessian_body(values, positions, q, cells, grads, volume, kernel, constants, 2)


@numba.njit(cache=True)
def _hessian_3d(values, positions, q, cells, grads, volume, kernel, constants):
    _hessian_body(values, positions, q, cells, grads, volume, kernel, constants, 3)


@numba.njit(cache=True)
def _hessian_surface(values, positions, q, cells, grads, frame, volume, kernel, constants):
    A, C, T, K, coords, eli, perm = _hessian_scratch(3, 3, 2)
    for c in range(cells.shape[0]):
        deformation_surface(q, cells, grads, frame, c, A)
        C[:] = 0.0
        _call(kernel, C, A, constants, coords, eli, perm)
        _add_cell_hessian(values, positions, grads, volume[c], c, C, T, K, 3, 3, 2)


_HESSIAN_LOOPS = {2: _hessian_2d, 3: _hessian_3d}


@numba.njit(cache=True)
def _cell_positions(indptr, indices, cells, d):
    """For every cell entry (row a·d+i, column b·d+k of the local matrix), its index in the CSR arrays."""
    nc, nv = cells.shape
    m = nv * d
    positions = np.empty((nc, m * m), np.int32)
    for c in range(nc):
        for a in range(nv):
            for i in range(d):
                r = cells[c, a] * d + i
                lo, hi = indptr[r], indptr[r + 1]
                for b in range(nv):
                    for k in range(d):
                        col = cells[c, b] * d + k
                        p = lo + np.searchsorted(indices[lo:hi], col)
                        positions[c, (a * d + i) * m + b * d + k] = p
    return positions


def _csr_pattern(cells, d, n_dofs):
    """Rows and columns of the local dofs the owned cells couple (sorted, unique per row)."""
    nc, nv = cells.shape
    dofs = (cells[:, :, None] * d + np.arange(d)).reshape(nc, nv * d).astype(np.int64)
    rows = np.repeat(dofs, nv * d, axis=1).ravel()
    cols = np.tile(dofs, (1, nv * d)).ravel()
    key = np.unique(rows * n_dofs + cols)
    rows, cols = key // n_dofs, key % n_dofs
    indptr = np.zeros(n_dofs + 1, np.int32)
    np.add.at(indptr, rows + 1, 1)
    return np.cumsum(indptr).astype(np.int32), cols.astype(np.int32)
