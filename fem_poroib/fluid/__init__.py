"""The fluid and its coupling to the structures: the periodic grid, Stokes by FFT, delta kernels, S and S*.

* :mod:`~fem_poroib.fluid.stokes` -- :class:`PeriodicGrid` and the spectral Stokes solver (eqs. 14, 38);
* :mod:`~fem_poroib.fluid.kernels` -- the regularized delta kernels (Peskin 4-point, 3-point, cosine):
  each kernel's formula and the compiled stencil pass, the one file a new kernel touches;
* :mod:`~fem_poroib.fluid.transfer` -- spreading S (eq. 10) and interpolation S* (eq. 11): the
  compiled loops, :class:`~fem_poroib.fluid.transfer.StencilTransfer` (what every transfer shares)
  and :class:`Transfer` on the replicated grid;
* :mod:`~fem_poroib.fluid.distributed` -- the same on blocks of a distributed grid (mpi4py-fft):
  :class:`~fem_poroib.fluid.distributed.DistributedStokes`, ``BlockTransfer`` (x-slabs, or x–y pencils in 3-D);
* :mod:`~fem_poroib.fluid.coupling` -- :class:`FluidCoupling`: grid + solver + transfer, by layout.
"""

from .coupling import DISTRIBUTED, GRID_LAYOUTS, FluidCoupling, choose_layout
from .kernels import DEFAULT_KERNEL, KERNELS, DeltaKernel, get_kernel
from .stokes import BACKENDS, PeriodicGrid, StokesFFT, empty_grid, fftw_available
from .transfer import Transfer

__all__ = ["PeriodicGrid", "StokesFFT", "BACKENDS", "fftw_available", "empty_grid", "DeltaKernel", "KERNELS",
           "DEFAULT_KERNEL", "get_kernel", "Transfer", "FluidCoupling", "GRID_LAYOUTS", "DISTRIBUTED", "choose_layout"]
