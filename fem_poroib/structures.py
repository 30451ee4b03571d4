"""Lagrangian structures: the poroelastic network (a P1 finite-element structure) and closed curves.

The network occupies the reference domain Γ with material coordinate ``s``; its current
position is ``X(s, t) = s + q(s, t)`` with ``q`` the displacement, a vector P1 function on
the (gmsh) mesh of Γ.  The nodal area weight of eq. (27)/(33),

    dA_k = (1/3) Σ_{T ∋ k} |T|,

is the lumped P1 mass ∫_Γ φ_k ds.  Each rank owns a set of nodes (the dolfinx index map's
owned block) and holds the positions of the ghost nodes of its cells; the fluid coupling
works on owned nodes only, so every node is spread and updated exactly once.
"""

import math
from typing import Protocol

import numba
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from . import compat
from .errors import ParameterError, check, is_integer, is_real
from .meshes import enclosed_volume, in_cap, signed_volumes, smallest_angle, triangle_normals

__all__ = ["Structure", "Network", "Surface", "Curve"]


class Structure(Protocol):
    """What the immersed system asks of every structure it moves (:class:`Network`, :class:`Surface`, :class:`Curve`).

    A structure's *owned* points are the ones this rank moves; ``local_state`` is every array a
    step changes (a network's owned and ghost displacements).  A ``distributed`` structure is
    split among the ranks (each checkpoint file holds a rank's part, :meth:`rank_state`); a
    replicated one is held whole by every rank, which move their copies identically, and enters
    the grid and the global norms from rank 0 only (``spreads``, ``counts_in_norms``).
    """

    name: str
    comm: object
    dim: int
    n_owned: int
    s: np.ndarray  # reference positions of the owned points, (n_owned, dim)
    spreads: bool
    counts_in_norms: bool
    distributed: bool

    @property
    def weights(self) -> np.ndarray:
        """Quadrature weight of each owned point (area dA or arclength ds)."""

    @property
    def owned_state(self) -> np.ndarray:
        """The (n_owned, dim) array this rank updates, as a view."""

    @property
    def local_state(self) -> np.ndarray:
        """Every array a step changes, as a view."""

    @property
    def reference_state(self):
        """What ``owned_state`` holds at rest (its difference from it is the displacement, the
        length that relative tolerances are taken of)."""

    @property
    def spacing(self) -> float:
        """A typical point spacing (the finite-difference scale of the stability estimate)."""

    def sync(self) -> None:
        """Bring ghost copies up to date after the owned state was written."""

    def positions_into(self, out: np.ndarray) -> np.ndarray:
        """Current positions of the owned points into ``out`` (n_owned, dim); returns ``out``."""

    def state_check(self):
        """None if the state is usable, else what is wrong (collective)."""

    def gather_state(self):
        """The whole state for a gathered checkpoint, on rank 0 (None elsewhere; collective)."""

    def restore_state(self, data, name=None, whole=True) -> None:
        """Set the state from a checkpoint's arrays (collective)."""


class Network:
    """A P1 network on a dolfinx mesh: reference coordinates, displacement, nodal areas."""

    def __init__(self, msh):
        self.mesh = msh
        self.comm = msh.comm
        self.dim = msh.geometry.dim
        self.tdim = msh.topology.dim
        self.V = compat.vector_function_space(msh)
        self.q = fem.Function(self.V, name="displacement")
        imap = self.V.dofmap.index_map
        self.n_owned = imap.size_local
        self.n_local = imap.size_local + imap.num_ghosts
        self.n_global = imap.size_global
        d = self.dim
        tdim = msh.topology.dim
        nc = msh.topology.index_map(tdim).size_local
        all_cells = compat.cell_dofs(self.V)
        # For P1 the dofs are the geometry nodes: map each local dof to its node through the cells,
        # so that s is an exact copy of the mesh coordinates whatever the partition.
        node_of_dof = np.empty(self.n_local, dtype=np.int64)
        node_of_dof[all_cells.ravel()] = compat.geometry_dofmap(msh).ravel()
        self.s_local = np.ascontiguousarray(msh.geometry.x[node_of_dof, :d])
        self.s = self.s_local[: self.n_owned]
        # Displacement of the owned nodes, as an (n_owned, d) view into the dolfinx array.
        self.q_owned = self.q.x.array[: self.n_owned * d].reshape(-1, d)
        self.q_local = self.q.x.array[: self.n_local * d].reshape(-1, d)
        self.cells = np.ascontiguousarray(all_cells[:nc], dtype=np.int32)
        self.n_local_cells = len(all_cells)  # owned cells (``cells``), then ghosts: what a mask of cells covers
        self.dA_local = self._nodal_areas()  # owned and ghost nodes
        self.dA = self.dA_local[: self.n_owned]
        self.reference_volume = self.comm.allreduce(float(self.dA.sum()), op=MPI.SUM)
        self._inv_ref_det = self._inverse_reference_measures()
        self._X_local = np.empty_like(self.s_local)  # the positions min_jacobian gathers from
        self.global_ids_local = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)[node_of_dof]
        self.global_ids = self.global_ids_local[: self.n_owned]

    # --- geometry -------------------------------------------------------------------
    def _inverse_reference_measures(self):
        """1 / (each cell's signed reference volume times d!), what min_jacobian scales by."""
        return 1.0 / signed_volumes(self.s_local, self.cells)

    def _nodal_areas(self):
        v = ufl.TestFunction(self.V)
        ones = ufl.as_vector([1.0] * self.dim)
        work = fem.Function(self.V)
        areas = compat.form(ufl.inner(v, ones) * ufl.dx, what=f"the nodal areas of {self._kind()}")
        compat.assemble_vector_into(work.x.array, areas)
        compat.scatter_reverse_add(work.x)
        work.x.scatter_forward()
        return np.ascontiguousarray(work.x.array[: self.n_local * self.dim : self.dim])

    # --- what the immersed system asks of every structure (Structure) --------------------
    name = "network"  # a scene names each of its networks
    spreads = True  # every owned node is spread once, by its owner
    counts_in_norms = True
    distributed = True  # each rank owns part of the nodes

    @property
    def weights(self):
        """Quadrature weight of each owned node: its area dA (eq. 33)."""
        return self.dA

    @property
    def owned_state(self):
        """The state this rank updates: the owned nodes' displacement (a view)."""
        return self.q_owned

    @property
    def local_state(self):
        """The whole local state, ghosts included (a view): what a step changes."""
        return self.q_local

    reference_state = 0.0  # the state is the displacement itself

    def sync(self):
        self.update_ghosts()

    def _kind(self):
        return f"a {self.dim}-D network"

    @property
    def spacing(self):
        """A typical node spacing: (reference volume / nodes)^(1/d) (d: the mesh's own dimension)."""
        return (self.reference_volume / max(self.n_global, 1)) ** (1.0 / self.tdim)

    def gather_state(self):
        """Reference coordinates, displacement, areas and input ids of every node, on rank 0 (collective)."""
        s, q, dA, ids = (self.gather(a) for a in (self.s, self.q_owned, self.dA, self.global_ids))
        return None if s is None else {"s": s, "q": q, "dA": dA, "ids": ids}

    def rank_state(self):
        """This rank's part of :meth:`gather_state` (its owned nodes, by input id; no communication)."""
        order = np.argsort(self.global_ids, kind="stable")
        return {"s": self.s[order], "q": self.q_owned[order], "dA": self.dA[order], "ids": self.global_ids[order]}

    def owns_state(self, data):
        """True if ``data`` is a :meth:`rank_state` of exactly this rank's nodes."""
        return "ids" in data and np.array_equal(data["ids"], np.sort(self.global_ids))

    def restore_state(self, data, name="network", whole=True):
        """Set the displacement from gathered arrays (input-ordered, any partition; collective).

        With ``whole=False`` the arrays need only hold this rank's nodes (a :meth:`rank_state`).
        Sets the owned nodes only (no communication, so that a failed check on one rank can be
        agreed on before any collective): the caller updates the ghosts (:meth:`sync`).
        """
        ids, s_all, q_all = data["ids"], data["s"], data["q"]
        at = np.searchsorted(ids, self.global_ids)
        inside = at < ids.size
        if ((whole and ids.size != self.n_global) or not np.all(inside)
                or not np.array_equal(ids[np.minimum(at, ids.size - 1)], self.global_ids)
                or not np.array_equal(s_all[at], self.s)):
            raise ParameterError("restart", f"the checkpoint's {name} is another network (nodes or coordinates differ)")
        self.q_owned[:] = q_all[at]

    def state_check(self):
        """None if the state is usable, else what is wrong (collective)."""
        j = self.min_jacobian()
        if j != j:
            return "NaN/Inf in the network positions"
        if not j > 0:
            return f"a network element with J = det A = {j:.3g} <= 0 (inverted)"
        return None

    @property
    def X(self):
        """Current positions of the owned nodes, (n_owned, d) (a new array)."""
        return self.s + self.q_owned

    def positions_into(self, out):
        """Current owned positions written into ``out`` without allocating."""
        np.add(self.s, self.q_owned, out=out)
        return out

    def set_displacement(self, q_of_s):
        """Set q(s) from a function of the reference coordinates (M, d) → (M, d), on owned and ghost nodes."""
        self.q_local[:] = q_of_s(self.s_local)

    def update_ghosts(self):
        self.q.x.scatter_forward()

    def min_jacobian(self):
        """Smallest J = det A over the cells (collective: the global minimum); NaN if any rank has a NaN."""
        np.add(self.s_local, self.q_local, out=self._X_local)
        j = _min_det_ratio(self._X_local, self.cells, self._inv_ref_det)
        if self.comm.size > 1:  # MPI's MIN may drop a NaN: reduce -inf for it, then map it back
            j = self.comm.allreduce(-np.inf if j != j else j, op=MPI.MIN)
            j = np.nan if j == -np.inf else j
        return j

    # --- gathering ----------------------------------------------------------------------
    def gather(self, owned_array, root=0):
        """Gather an owned-node array to ``root`` in input-mesh order (every node once); None elsewhere."""
        parts = self.comm.gather((self.global_ids, np.asarray(owned_array)), root=root)
        if self.comm.rank != root:
            return None
        ids = np.concatenate([p[0] for p in parts])
        vals = np.concatenate([p[1] for p in parts])
        return vals[np.argsort(ids, kind="stable")]

    def boundary_loop(self):
        """The boundary nodes of a 2-D network in order around it (counter-clockwise), on every rank.

        Returns (input node numbers, reference coordinates), found from the mesh topology (edges
        of exactly one triangle), so any shape works and the answer does not depend on the
        partition (collective).  Refused for a boundary that is not one closed loop.
        """
        check(self.dim == 2, "network", "a boundary loop is defined for 2-D networks", self.dim)
        ids = self.global_ids_local[self.cells]
        parts = self.comm.gather(ids, root=0)
        s_all = self.gather(self.s)
        result = None
        if self.comm.rank == 0:
            cells = np.unique(np.sort(np.concatenate(parts), axis=1), axis=0)  # ghost cells counted once
            edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
            uniq, count = np.unique(edges, axis=0, return_counts=True)
            boundary = uniq[count == 1]
            neighbours = {}
            for i, j in boundary:
                neighbours.setdefault(i, []).append(j)
                neighbours.setdefault(j, []).append(i)
            ok = all(len(v) == 2 for v in neighbours.values())
            loop = [int(boundary[0, 0])] if ok else []
            prev = None
            while ok and len(loop) <= len(neighbours):
                a, b = neighbours[loop[-1]]
                nxt = b if a == prev else a
                if nxt == loop[0]:
                    break
                prev = loop[-1]
                loop.append(int(nxt))
            if ok and len(loop) == len(neighbours):
                loop = np.array(loop, dtype=np.int64)
                x = s_all[loop]
                if np.sum(x[:, 0] * np.roll(x[:, 1], -1) - np.roll(x[:, 0], -1) * x[:, 1]) < 0:
                    loop = loop[::-1].copy()  # counter-clockwise
                result = (loop, s_all[loop].copy())
        result = self.comm.bcast(result, root=0)
        if result is None:
            raise ParameterError("network", "the mesh boundary is not a single closed loop (holes or pinches)")
        return result

    def boundary_surface(self):
        """The boundary of a 3-D network as a closed triangle surface, on every rank (collective).

        Returns (input node numbers of the boundary nodes, their reference coordinates, the boundary
        triangles numbered 0.. along those nodes): the faces of exactly one tetrahedron, found from the
        mesh topology, so the answer does not depend on the partition.  A surface made of them
        (:func:`fem_poroib.meshes.surface_mesh`) has node i at network node ``ids[i]``.
        """
        check(self.dim == 3 and self.tdim == 3, "network", "a boundary surface is a 3-D network's", self.dim)
        parts = self.comm.gather(self.global_ids_local[self.cells], root=0)
        s_all = self.gather(self.s)
        result = None
        if self.comm.rank == 0:
            cells = np.unique(np.sort(np.concatenate(parts), axis=1), axis=0)  # ghost cells counted once
            faces = np.sort(np.concatenate([cells[:, [0, 1, 2]], cells[:, [0, 1, 3]], cells[:, [0, 2, 3]],
                                            cells[:, [1, 2, 3]]]), axis=1)
            uniq, count = np.unique(faces, axis=0, return_counts=True)
            boundary = uniq[count == 1]
            ids = np.unique(boundary)
            result = ids, s_all[ids].copy(), np.searchsorted(ids, boundary)
        return self.comm.bcast(result, root=0)

    def quality(self):
        """Edge-length mean, coefficient of variation and minimum angle (degrees) over all cells (collective)."""
        x = self.s_local
        c = self.cells
        nv = c.shape[1]
        pairs = [(i, j) for i in range(nv) for j in range(i + 1, nv)]
        lengths = np.concatenate([np.linalg.norm(x[c[:, i]] - x[c[:, j]], axis=1) for i, j in pairs])
        n = self.comm.allreduce(lengths.size)
        mean = self.comm.allreduce(lengths.sum()) / n
        var = self.comm.allreduce(((lengths - mean) ** 2).sum()) / n
        angle = self.comm.allreduce(smallest_angle(x, c) if self.dim == 2 else 180.0, op=MPI.MIN)
        return {"edge_mean": mean, "edge_cv": np.sqrt(var) / mean, "min_angle_deg": angle}


class Surface(Network):
    """A closed triangulated surface in 3-D (a membrane, a cortex): a P1 finite-element surface.

    The dolfinx mesh is of triangles in 3-D (topological dimension 2, geometric dimension 3), made by
    :func:`fem_poroib.meshes.sphere_surface` and its siblings or read from a file, and oriented
    outward.  Like a :class:`Network` it holds reference positions ``s``, the displacement ``q`` (a P1
    vector function with 3 components), and the lumped nodal areas ``dA``, its quadrature weights
    (Σ dA is the discrete area); it is distributed by dolfinx like a network, and moves, spreads,
    checkpoints and restores as one.  Its energies are integrals over its reference area of a law of
    the surface's deformation (:mod:`fem_poroib.forces.membranes`).

    The state check refuses NaN, a degenerate triangle (area ratio to the reference ≤ 0) and a fold:
    two triangles on one of this rank's edges whose normals point against each other (an angle above
    150° between them; a rotation of the whole surface leaves every such angle as it was).
    """

    name = "surface"
    FOLD = -0.866  # cos 150°: the normals of two triangles on one edge at least this opposed are a fold

    def __init__(self, msh):
        check(msh.topology.dim == 2 and msh.geometry.dim == 3, "surface",
              "must be a mesh of triangles in 3-D (topological dimension 2, geometric dimension 3)",
              (msh.topology.dim, msh.geometry.dim))
        super().__init__(msh)
        self._pairs = _edge_pairs(self.cells)  # the two local triangles on each interior edge of this rank's

    def _inverse_reference_measures(self):
        """1 / (twice each triangle's reference area)."""
        return 1.0 / np.linalg.norm(triangle_normals(self.s_local, self.cells), axis=1)

    def _kind(self):
        return "a surface"

    def min_jacobian(self):
        """Smallest area ratio (current / reference) over the triangles, −1 if two triangles on an edge are
        folded over each other (collective: the global minimum); NaN if any rank has a NaN."""
        np.add(self.s_local, self.q_local, out=self._X_local)
        j = _min_area_ratio(self._X_local, self.cells, self._inv_ref_det, self._pairs, self.FOLD)
        if self.comm.size > 1:
            j = self.comm.allreduce(-np.inf if j != j else j, op=MPI.MIN)
            j = np.nan if j == -np.inf else j
        return j

    def state_check(self):
        j = self.min_jacobian()
        if j != j:
            return "NaN/Inf in the surface positions"
        if j == -1.0:
            return "two triangles of a surface folded over each other (normals more than 150° apart)"
        if not j > 0:
            return f"a surface triangle with area ratio {j:.3g} <= 0 (degenerate)"
        return None

    def area(self):
        """The current area, Σ of the owned triangles' areas (collective)."""
        X = self.s_local + self.q_local
        return self.comm.allreduce(0.5 * float(np.linalg.norm(triangle_normals(X, self.cells), axis=1).sum()))

    def enclosed_volume(self):
        """The current enclosed volume, Σ x0 · (x1 × x2) / 6 over the owned triangles (collective)."""
        return self.comm.allreduce(enclosed_volume(self.s_local + self.q_local, self.cells))

    def triangles(self):
        """(reference positions of every node in input order, every triangle in input node numbers), on
        every rank (collective): the surface as a whole, e.g. to make a scaled copy of it."""
        parts = self.comm.gather(self.global_ids_local[self.cells], root=0)
        s_all = self.gather(self.s)
        result = (s_all, np.concatenate(parts)) if self.comm.rank == 0 else None
        return self.comm.bcast(result, root=0)

    def reference_area(self):
        """The reference area Σ dA (collective)."""
        return self.comm.allreduce(float(self.dA.sum()))

    def reference_volume_enclosed(self):
        """The volume the reference surface encloses (collective)."""
        return self.comm.allreduce(enclosed_volume(self.s_local, self.cells))

    def boundary_loop(self):
        raise ParameterError("surface", "a closed surface has no boundary loop")

    def cells_in_cap(self, center, axis, half_angle):
        """A boolean mask over this rank's local cells (owned, then ghosts, dolfinx's local order): True for
        the triangles of the cap about ``axis`` seen from ``center``, the 3-D form of a removed sector.

        A triangle is in the cap if its reference centroid c satisfies ∠(c − center, axis) ≤ half_angle
        (the angle in [0, π], from atan2(|(c − center) × axis|, (c − center) · axis)); on a sphere about
        ``center`` of radius R the cap's area is 2πR²(1 − cos half_angle), to the mesh's resolution.
        ``SurfaceForce(surface, material, cells=~surface.cells_in_cap(...))`` ablates the cap.
        """
        center, axis = np.asarray(center, dtype=float), np.asarray(axis, dtype=float)
        check(center.shape == (3,) and bool(np.all(np.isfinite(center))), "center", "must be a finite point in 3-D",
              center.tolist())
        check(axis.shape == (3,) and bool(np.all(np.isfinite(axis))) and np.linalg.norm(axis) > 0, "axis",
              "must be a finite non-zero vector in 3-D", axis.tolist())
        check(is_real(half_angle) and 0 <= half_angle <= math.pi, "half_angle", "must be an angle in [0, pi]",
              half_angle)
        return in_cap(self.s_local[compat.cell_dofs(self.V)].mean(axis=1), center, axis, half_angle)

    def quality(self):
        """Edge-length mean and coefficient of variation, and the smallest angle (degrees) (collective)."""
        out = super().quality()
        x, c = self.s_local, self.cells
        angles = []
        for k in range(3):
            a, b = x[c[:, (k + 1) % 3]] - x[c[:, k]], x[c[:, (k + 2) % 3]] - x[c[:, k]]
            cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
            angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        local = float(np.min(angles)) if c.size else 180.0
        out["min_angle_deg"] = self.comm.allreduce(local, op=MPI.MIN)
        return out


def _edge_pairs(cells):
    """(m, 2) int32: the two triangles of ``cells`` on each edge that two of them share."""
    if not len(cells):
        return np.zeros((0, 2), dtype=np.int32)
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    tri = np.tile(np.arange(len(cells)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, tri = edges[order], tri[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    return np.ascontiguousarray(np.stack([tri[:-1][same], tri[1:][same]], axis=1), dtype=np.int32)


@numba.njit(cache=True)
def _min_area_ratio(X, cells, inv_ref, pairs, fold):
    """min over the triangles of current / reference area (twice the area over twice the area); −1 if the
    unit normals of the two triangles of some pair have a dot product below ``fold``; NaN if any position
    is NaN or infinite."""
    nc = cells.shape[0]
    normals = np.empty((nc, 3))
    jmin = np.inf
    nan = 0.0
    for c in range(nc):
        i0, i1, i2 = cells[c, 0], cells[c, 1], cells[c, 2]
        ax, ay, az = X[i1, 0] - X[i0, 0], X[i1, 1] - X[i0, 1], X[i1, 2] - X[i0, 2]
        bx, by, bz = X[i2, 0] - X[i0, 0], X[i2, 1] - X[i0, 1], X[i2, 2] - X[i0, 2]
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        nan += length * 0.0
        j = length * inv_ref[c]
        jmin = min(jmin, j)
        scale = 1.0 / length if length > 0 else 0.0
        normals[c, 0], normals[c, 1], normals[c, 2] = nx * scale, ny * scale, nz * scale
    if nan != nan:
        return np.nan
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        if normals[a, 0] * normals[b, 0] + normals[a, 1] * normals[b, 1] + normals[a, 2] * normals[b, 2] < fold:
            return -1.0
    return jmin


@numba.njit(cache=True)
def _min_det_ratio(X, cells, inv_ref_det):
    """min over cells of det(A) = det(current edges) / det(reference edges), P1 simplices, 2-D or 3-D,
    from the positions X; NaN if any is NaN or infinite (a running sum of j·0 carries it: a minimum
    would drop a NaN)."""
    jmin = np.inf
    nan = 0.0
    e = np.empty((3, 3))
    if X.shape[1] == 2:
        for c in range(cells.shape[0]):
            i0, i1, i2 = cells[c, 0], cells[c, 1], cells[c, 2]
            x0, y0 = X[i0, 0], X[i0, 1]
            j = ((X[i1, 0] - x0) * (X[i2, 1] - y0) - (X[i1, 1] - y0) * (X[i2, 0] - x0)) * inv_ref_det[c]
            nan += j * 0.0
            jmin = min(jmin, j)
    else:
        for c in range(cells.shape[0]):
            i0 = cells[c, 0]
            for k in range(3):
                ik = cells[c, k + 1]
                for m in range(3):
                    e[k, m] = X[ik, m] - X[i0, m]
            j = (e[0, 0] * (e[1, 1] * e[2, 2] - e[1, 2] * e[2, 1])
                 - e[0, 1] * (e[1, 0] * e[2, 2] - e[1, 2] * e[2, 0])
                 + e[0, 2] * (e[1, 0] * e[2, 1] - e[1, 1] * e[2, 0])) * inv_ref_det[c]
            nan += j * 0.0
            jmin = min(jmin, j)
    return np.nan if nan != nan else jmin


class Curve:
    """A closed curve of M points (the membrane and cortex of Sec. 4.1), in 2-D.

    Point k sits at reference position ``s[k]``; segment k joins points k and k+1 (cyclically), of
    reference length ``seg0[k]``, and the point's quadrature weight is half of its two segments,
    ``ds[k] = (seg0[k-1] + seg0[k]) / 2`` (so Σ ds = the reference perimeter).  Curves are small:
    every rank holds the whole curve and moves its copy identically (the Eulerian grid is
    replicated); only rank 0 spreads its forces (``spreads``), so each point enters the grid once.
    """

    def __init__(self, X0, comm=MPI.COMM_WORLD, name="curve"):
        X0 = np.array(X0, dtype=np.float64)
        if X0.ndim != 2 or X0.shape[1] != 2 or X0.shape[0] < 3:
            raise ParameterError(name, "curve points must be an (M, 2) array with M >= 3", X0.shape)
        check(bool(np.all(np.isfinite(X0))), name, "curve points must be finite")
        self.name = name
        self.comm = comm
        self.dim = 2
        self.n = X0.shape[0]
        self.s = X0.copy()
        self.X = X0.copy()
        self.seg0 = np.linalg.norm(np.roll(X0, -1, axis=0) - X0, axis=1)
        check(bool(np.all(self.seg0 > 0)), name, "consecutive curve points must be distinct")
        self.ds = (self.seg0 + np.roll(self.seg0, 1)) / 2
        self.perimeter0 = float(self.seg0.sum())
        self.spreads = comm.rank == 0  # one copy enters the grid
        self.counts_in_norms = comm.rank == 0
        self.n_owned = self.n  # every rank moves its copy

    # --- what the immersed system asks of every structure (Structure) --------------------
    distributed = False  # every rank holds the whole curve

    @property
    def weights(self):
        return self.ds

    @property
    def owned_state(self):
        return self.X

    local_state = owned_state

    @property
    def reference_state(self):
        return self.s  # the state is the positions

    def sync(self):
        pass

    @property
    def spacing(self):
        return float(np.mean(self.ds))

    def gather_state(self):
        return {"s": self.s, "X": self.X} if self.comm.rank == 0 else None

    def restore_state(self, data, name=None, whole=True):
        if "X" not in data or data["X"].shape != self.X.shape or not np.array_equal(data["s"], self.s):
            raise ParameterError("restart", f"the checkpoint has no curve {name or self.name!r} of this shape")
        self.X[:] = data["X"]

    def positions_into(self, out):
        out[:] = self.X
        return out

    def state_check(self):
        """None if usable; NaN/Inf, or points gone further than 100 perimeters (a blow-up), are not."""
        moved = _largest_move(self.X, self.s)  # NaN if any position is NaN or Inf
        if not math.isfinite(moved):
            return f"NaN/Inf in the positions of curve {self.name!r}"
        if moved > 100 * self.perimeter0:
            return f"curve {self.name!r} moved more than 100 perimeters (blowing up)"
        return None

    @classmethod
    def circle(cls, center, radius, M, comm=MPI.COMM_WORLD, name="curve"):
        """M points equally spaced in the angle θ ∈ [−π, π) on a circle (θ_k = −π + 2πk/M)."""
        check(is_real(radius) and radius > 0, "radius", "must be finite and > 0", radius)
        check(is_integer(M) and M >= 3, "M", "a closed curve needs at least 3 points", M)
        theta = -np.pi + 2 * np.pi * np.arange(M) / M
        X0 = np.asarray(center, dtype=float) + radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)
        curve = cls(X0, comm, name)
        curve.theta = theta
        return curve

    def enclosed_area(self):
        """Area inside the current curve (shoelace formula; positive for counter-clockwise points)."""
        return _shoelace(self.X)


@numba.njit(cache=True)
def _shoelace(X):
    """The signed area of the closed polygon X (M, 2)."""
    M = X.shape[0]
    twice = 0.0
    for m in range(M):
        n = (m + 1) % M
        twice += X[m, 0] * X[n, 1] - X[n, 0] * X[m, 1]
    return 0.5 * twice


@numba.njit(cache=True)
def _largest_move(X, s):
    """max |X − s| over the components, NaN if any entry of X is NaN or ±Inf."""
    worst = 0.0
    for i in range(X.shape[0]):
        for c in range(X.shape[1]):
            d = abs(X[i, c] - s[i, c])
            if not d <= 1.7e308:  # NaN or Inf
                return math.nan
            worst = max(worst, d)
    return worst
