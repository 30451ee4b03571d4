"""The compiled force path against dolfinx's assembly, on however many ranks this runs on.

Run by tests/test_force_path.py serially and under ``mpirun -n 2``; prints one line per case,
``case force_error hessian_error path``, errors relative to the largest reference entry (the
largest over the ranks), and exits 1 if any exceeds 1e-12.
"""

import sys

import numpy as np
import ufl
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.forces import HyperelasticForce, Material, contracting_neo_hookean, linear_elastic, neo_hookean
from fem_poroib.structures import Network

TOL = 1e-12


def svk(A, p):
    """Saint Venant-Kirchhoff, written here as a user would."""
    E = (A.T * A - ufl.Identity(A.ufl_shape[0])) / 2
    return p.mu * ufl.tr(E * E) + p.lam / 2 * ufl.tr(E) ** 2


def mooney_rivlin(A, p):
    """A compressible Mooney-Rivlin density, written here as a user would."""
    n = A.ufl_shape[0]
    C = A.T * A
    J = ufl.det(A)
    I1, I2 = ufl.tr(C), (ufl.tr(C) ** 2 - ufl.tr(C * C)) / 2
    return p.c1 * (I1 - n) + p.c2 * (I2 - n) - 2 * (p.c1 + 2 * p.c2) * ufl.ln(J) + p.k / 2 * (J - 1) ** 2


MATERIALS = {
    "neo-hookean": lambda: neo_hookean(0.05, 0.07),
    "linear": lambda: linear_elastic(0.05, 0.07),
    "contracting": lambda: contracting_neo_hookean(0.05, 0.07),
    "svk": lambda: Material("svk", svk, {"mu": 1.0, "lam": 2.0}),
    "mooney-rivlin": lambda: Material("mooney-rivlin", mooney_rivlin, {"c1": 0.3, "c2": 0.1, "k": 2.0}),
}


def deformed_network(dim):
    comm = MPI.COMM_WORLD
    msh = meshes.disk(comm, R=0.3, h=0.05) if dim == 2 else meshes.ball(comm, R=0.3, h=0.12)
    net = Network(msh)

    shear = 0.15 * np.eye(dim, k=1) - 0.05 * np.eye(dim, k=-1) + 0.1 * np.eye(dim)

    def q(s):  # a large smooth deformation: a stretch, a shear and a wave (no element inverted)
        x = s[:, :dim] - 0.5
        return x @ shear.T + 0.01 * np.sin(7 * np.roll(s[:, :dim], 1, axis=1))

    net.set_displacement(q)
    return net


def csr_rows(A):
    """This rank's rows of a PETSc matrix as a dict {(row, column): value} of the global indices."""
    indptr, indices, values = A.getValuesCSR()
    start = A.getOwnershipRange()[0]
    rows = np.repeat(np.arange(indptr.size - 1) + start, np.diff(indptr))
    return dict(zip(zip(rows.tolist(), indices.tolist()), values.tolist()))


def compare(net, name):
    comm = net.comm
    material = MATERIALS[name]()
    fast = HyperelasticForce(net, material)
    general = HyperelasticForce(net, material, force_path="dolfinx")
    if name == "contracting":  # a run-time parameter change, after the kernels were compiled
        fast.compute()
        for force in (fast, general):
            force.set_parameter("g", 0.9)
    F, G = fast.compute().copy(), general.compute().copy()
    scale = comm.allreduce(float(np.abs(G).max()), op=MPI.MAX)
    force_error = comm.allreduce(float(np.abs(F - G).max()), op=MPI.MAX) / scale
    K, L = fast.create_stiffness_matrix(), general.create_stiffness_matrix()
    fast.assemble_stiffness(K)
    general.assemble_stiffness(L)
    fast.assemble_stiffness(K)  # re-assembly into the same matrix
    k, l = csr_rows(K), csr_rows(L)
    keys = set(k) | set(l)
    diff = max((abs(k.get(key, 0.0) - l.get(key, 0.0)) for key in keys), default=0.0)
    big = max((abs(v) for v in l.values()), default=0.0)
    hessian_error = comm.allreduce(diff, op=MPI.MAX) / comm.allreduce(big, op=MPI.MAX)
    return fast.force_path, force_error, hessian_error


def main(argv):
    dims = [int(a) for a in argv] or [2, 3]
    worst = 0.0
    for dim in dims:
        net = deformed_network(dim)
        for name in MATERIALS:
            path, fe, he = compare(net, name)
            worst = max(worst, fe, he)
            if MPI.COMM_WORLD.rank == 0:
                print(f"{dim}d-{name} {fe:.3e} {he:.3e} {path}", flush=True)
    return 0 if worst <= TOL else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
