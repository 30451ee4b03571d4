"""Run by tests/test_distributed.py (serially and under mpirun): the slab solver against the replicated one."""

import sys

import numpy as np
from mpi4py import MPI

from fem_poroib.distributed import DistributedStokes
from fem_poroib.fluid import PeriodicGrid, StokesFFT

comm = MPI.COMM_WORLD
worst = 0.0
for dim, N in ((2, 32), (3, 16), (3, 24)):
    grid = PeriodicGrid(N=N, dim=dim)
    f = comm.bcast(np.random.default_rng(dim * N).standard_normal(grid.vector_shape) if comm.rank == 0 else None)
    ref = StokesFFT(grid, 0.7, backend="scipy").solve(f)
    solver = DistributedStokes(grid, 0.7, comm)
    local = solver.solve(solver.scatter(f))
    assert local.shape == (dim,) + solver.local_shape
    u = solver.gather(local)
    if comm.rank == 0:
        worst = max(worst, float(np.abs(u - ref).max() / np.abs(ref).max()))
        assert solver.local_shape[0] == N // comm.size or comm.size > N
if comm.rank == 0:
    print(f"worst relative difference {worst:.3e}")
    sys.exit(0 if worst < 1e-10 else 1)
