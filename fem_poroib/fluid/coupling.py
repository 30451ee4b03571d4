"""The fluid half of the system: a periodic grid, its Stokes solver and a delta-kernel transfer.

:class:`FluidCoupling` is what a system is given as its fluid; ``build`` makes the grid, the
solver and the transfer for a layout: the replicated grid (every rank holds all of it) or the
distributed one (x-slabs, :mod:`fem_poroib.fluid.distributed`), ``auto`` choosing between them.
"""

from dataclasses import dataclass

from mpi4py import MPI

from ..errors import check
from .distributed import BlockTransfer, DistributedStokes, available
from .stokes import PeriodicGrid, StokesFFT
from .transfer import Transfer

__all__ = ["FluidCoupling", "GRID_LAYOUTS", "DISTRIBUTED", "choose_layout"]


GRID_LAYOUTS = ("replicated", "distributed", "pencils")  # what a FluidCoupling is; "auto" chooses (below)
# the distributed layouts and how each cuts the grid (fem_poroib.fluid.distributed): x-slabs, x–y pencils (3-D)
DISTRIBUTED = {"distributed": "slabs", "pencils": "pencils"}
# "auto": the distributed grid for 3-D grids of more than 128³ points on more than one rank, where it was
# measured faster (benchmarks/scaling.py on 2 ranks: 162³ 648 against 801 ms per step, 256³ 1192 against
# 1498; at 128³ they tie, 308 against 315, and on one rank the replicated one is faster at 128³)
AUTO_DISTRIBUTED_POINTS = 128 ** 3


def choose_layout(layout, N, dim, comm, fft="auto"):
    """The layout ``auto`` stands for (see AUTO_DISTRIBUTED_POINTS); any other value is returned as given.

    Never the distributed grid when an FFT library was asked for (that is the replicated solver's
    choice) or when the slabs would be thinner than the 4-point kernel's ghost layer.
    """
    if layout != "auto":
        return layout
    size = 1 if comm is None else comm.size
    big = dim == 3 and N ** dim > AUTO_DISTRIBUTED_POINTS
    ok = size > 1 and big and fft == "auto" and N // size >= 3 and available()
    return "distributed" if ok else "replicated"


@dataclass
class FluidCoupling:
    """The Eulerian half of the system: a periodic grid, a Stokes solver and a delta-kernel transfer.

    ``layout`` says where the grid lives: ``"replicated"`` (every rank holds all of it; the ranks'
    spread grids are summed), ``"distributed"`` (each rank holds one x-slab:
    :mod:`fem_poroib.fluid.distributed`) or ``"pencils"`` (3-D: each rank holds one x–y pencil, the
    z-axis whole, so that more ranks than N can share a grid); ``build(layout="auto")``, the default, takes the replicated
    grid except for 3-D grids above 128³ points on several ranks, where the distributed one was
    measured faster.  Eulerian fields (``body_force``,
    ``ImmersedSystem.u_grid``, the pressure) are then this rank's part: ``local_slice`` says which.
    """

    grid: object
    stokes: object
    transfer: object
    body_force: object = None  # a steady Eulerian force density (this rank's part) driving a background flow, or None
    layout: str = "replicated"

    @classmethod
    def build(cls, N, mu, L=1.0, dim=2, kernel="peskin4", comm=None, fft="auto", layout="auto"):
        check(layout in ("auto",) + GRID_LAYOUTS, "grid", f"must be one of auto, {', '.join(GRID_LAYOUTS)}", layout)
        grid = PeriodicGrid(N=N, dim=dim, L=L)
        layout = choose_layout(layout, N, dim, comm, fft)
        if layout in DISTRIBUTED:
            check(fft == "auto", "fft", "the distributed grid transforms with mpi4py-fft; leave the FFT at auto", fft)
            stokes = DistributedStokes(grid, mu, comm or MPI.COMM_WORLD, DISTRIBUTED[layout])
            return cls(grid, stokes, BlockTransfer(grid, stokes, kernel), layout=layout)
        return cls(grid, StokesFFT(grid, mu, backend=fft, comm=comm), Transfer(grid, kernel, comm=comm))

    @property
    def local_slice(self):
        """The part of the global grid this rank holds (index slices along x, y, (z))."""
        if self.layout in DISTRIBUTED:
            return tuple(self.stokes.local_slice)
        return tuple(slice(0, self.grid.N) for _ in range(self.grid.dim))

    def shear_force(self, U0):
        """The steady body force f = μU₀(2π/L)² sin(2πy/L) x̂ on this rank's part of the grid, whose Stokes
        flow is the periodic shear flow u = U₀ sin(2πy/L) x̂ (peak speed U₀, shear rate 2πU₀/L at y = 0)."""
        import numpy as np

        coords, L = self.local_coordinates(), self.grid.L
        f = np.zeros((self.grid.dim,) + np.broadcast_shapes(*(c.shape for c in coords)))
        f[0] = 4 * np.pi**2 / L**2 * self.stokes.mu * U0 * np.sin(2 * np.pi * coords[1] / L)
        return f

    def local_coordinates(self):
        """This rank's node coordinates along each axis (a list of 1-D arrays, broadcastable with ij indexing)."""
        axes = self.grid.coordinates()
        return [a[s].reshape([-1 if b == i else 1 for b in range(self.grid.dim)])
                for i, (a, s) in enumerate(zip(axes, self.local_slice))]

    def probe(self, field, points):
        """A scalar grid field (this rank's part, as the solver returns it) at ``points`` (m, d), multilinearly
        between the grid's nodes, periodic; the same values on every rank (collective on a distributed
        grid: each rank adds the corners it holds, and the ranks' sums are summed)."""
        import numpy as np

        g = self.grid
        x = np.asarray(points, dtype=np.float64).reshape(-1, g.dim) / g.h
        i0 = np.floor(x).astype(np.int64)
        w = x - i0
        sl = self.local_slice
        out = np.zeros(len(x))
        for corner in np.ndindex(*(2,) * g.dim):
            idx = [(i0[:, k] + corner[k]) % g.N for k in range(g.dim)]
            held = np.ones(len(x), dtype=bool)
            for k, s in enumerate(sl):
                held &= (idx[k] >= s.start) & (idx[k] < s.stop)
            weight = np.prod([w[:, k] if corner[k] else 1 - w[:, k] for k in range(g.dim)], axis=0)
            local = tuple(np.where(held, idx[k] - sl[k].start, 0) for k in range(g.dim))
            out += np.where(held, weight * field[local], 0.0)
        if self.layout in DISTRIBUTED and self.stokes.comm.size > 1:
            total = np.empty_like(out)
            self.stokes.comm.Allreduce(out, total, op=MPI.SUM)
            return total
        return out
