"""Run by tests/test_distributed.py (serially and under mpirun): the distributed grid, in x-slabs and in
x–y pencils (3-D), against the replicated one.

1. Stokes: the distributed solver's velocity and pressure against the replicated solver's.
2. Transfer: spreading and interpolation on the blocks (points owned in a partition unrelated to
   the blocks, some outside the box) against the replicated transfer, for every kernel.
"""

import sys

import numpy as np
from mpi4py import MPI

from fem_poroib.fluid.distributed import BlockTransfer, DistributedStokes
from fem_poroib.fluid import PeriodicGrid, StokesFFT
from fem_poroib.fluid.transfer import Transfer

comm = MPI.COMM_WORLD
worst = {"stokes": 0.0, "spread": 0.0, "interpolate": 0.0}


def note(key, value):
    worst[key] = max(worst[key], comm.allreduce(float(value), op=MPI.MAX))


for dim, N, cut in ((2, 32, "slabs"), (3, 16, "slabs"), (3, 24, "slabs"), (3, 16, "pencils"), (3, 24, "pencils")):
    grid = PeriodicGrid(N=N, dim=dim)
    f = comm.bcast(np.random.default_rng(dim * N).standard_normal(grid.vector_shape) if comm.rank == 0 else None)
    ref_u, ref_p = StokesFFT(grid, 0.7, backend="scipy").solve(f, pressure=True)
    solver = DistributedStokes(grid, 0.7, comm, cut)
    local, p = solver.solve(solver.scatter(f), pressure=True)
    assert local.shape == (dim,) + solver.local_shape
    u = solver.gather(local)
    note("stokes", np.abs(local - solver.scatter(ref_u)).max() / np.abs(ref_u).max())
    note("stokes", np.abs(p - solver.scatter(ref_p[None])[0]).max() / np.abs(ref_p).max())
    if comm.rank == 0:
        assert np.abs(u - ref_u).max() <= 1e-12 * np.abs(ref_u).max()
        assert solver.local_shape[0] == N // comm.size or comm.size > N or cut == "pencils"
    if cut == "pencils" and comm.size == 4:  # a 2 x 2 grid of ranks: both x and y cut in halves
        assert solver.local_shape == (N // 2, N // 2, N)

for dim, N, kernel, cut in ((2, 32, "peskin4", "slabs"), (3, 16, "peskin4", "slabs"), (3, 20, "peskin3", "slabs"),
                            (2, 16, "cosine", "slabs"), (3, 16, "peskin4", "pencils"), (3, 20, "peskin3", "pencils")):
    grid = PeriodicGrid(N=N, dim=dim)
    rng = np.random.default_rng(dim + N)
    X = rng.uniform(-0.3, 1.3, (301, dim))  # some outside [0, 1)^d: periodic images
    F = rng.standard_normal(X.shape)
    u = rng.standard_normal(grid.vector_shape)
    ref = Transfer(grid, kernel)
    ref.set_points(X)
    f_ref, U_ref = ref.spread(F), ref.interpolate(u)
    mine = np.arange(len(X)) % comm.size == comm.size - 1 - comm.rank
    stokes = DistributedStokes(grid, 1.0, comm, cut)
    tr = BlockTransfer(grid, stokes, kernel)
    tr.set_points(X[mine])
    note("spread", np.abs(tr.spread(F[mine]) - stokes.scatter(f_ref)).max() / np.abs(f_ref).max())
    note("interpolate", np.abs(tr.interpolate(stokes.scatter(u)) - U_ref[mine]).max() / np.abs(U_ref).max())
    # a point with NaN on one rank: every rank raises the same one-line error (no rank waits for the others)
    bad = X[mine].copy()
    if comm.rank == comm.size - 1:
        bad[0, 0] = np.nan
    try:
        tr.set_points(bad)
        raise SystemExit("a NaN position was accepted")
    except ValueError as exc:
        assert "positions must be finite" in str(exc)
    lost = not tr.set_points(bad, strict=False)  # inside a run: the bad rank's points carry nothing, the run's check reports it
    assert comm.allreduce(lost, op=MPI.LOR) and lost == (comm.rank == comm.size - 1)
if comm.rank == 0:
    print("worst relative difference " + ", ".join(f"{k} {v:.3e}" for k, v in worst.items()))
    sys.exit(0 if max(worst.values()) < 1e-12 else 1)
