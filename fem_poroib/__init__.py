"""fem_poroib: the poroelastic immersed boundary method of Strychalski, Copos, Lewis & Guy (2015).

The package is organised by what changes for different reasons:

* structures   -- the network (gmsh-meshed P1 dolfinx structure): positions, nodal areas
* forces       -- strain energies in UFL and the nodal forces derived from them
* fluid, kernels, transfer -- the periodic grid, FFT Stokes solver, delta kernels, S and S*
* system, integrators      -- the network velocity dX/dt and the time steppers (a registry)
* compat (dolfinx version shims), meshes (gmsh builders), io, cli, reference (validation)
"""

__version__ = "0.1.0"
__all__ = ["compat", "meshes", "structures", "forces", "fluid", "kernels", "transfer", "system",
           "integrators", "io", "cli", "reference", "errors"]
