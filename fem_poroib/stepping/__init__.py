"""Time stepping: the integrators (a registry), their stability estimates, and the run loop.

* :mod:`~fem_poroib.stepping.schemes` -- the :class:`Integrator` base, :func:`register`, the
  explicit schemes (the paper's fractional step, Heun, RKC2, RKC2 split from the fluid), ``stable_dt``;
* :mod:`~fem_poroib.stepping.implicit` -- Newton on the energy's UFL Hessian and the implicit
  schemes (backward Euler, SDIRK2);
* :mod:`~fem_poroib.stepping.stability` -- spectral radii, the explicit limits;
* :mod:`~fem_poroib.stepping.simulation` -- :class:`Simulation`, the loop, composed of
  :mod:`~fem_poroib.stepping.control` (Δt), :mod:`~fem_poroib.stepping.guard` (checks),
  :mod:`~fem_poroib.stepping.checkpointer`, :mod:`~fem_poroib.stepping.progress` and
  :mod:`~fem_poroib.stepping.interrupts`.
"""

# implicit imports schemes first: the registry lists the explicit schemes, then backward-euler and sdirk2
from .implicit import COUPLINGS, SDIRK2, BackwardEuler, NetworkNewton, NewtonFailure
from .schemes import (INTEGRATORS, FractionalStepEuler, Heun, Integrator, PartitionedChebyshev, RungeKuttaChebyshev,
                      get_integrator, nice_dt, register, stable_dt)
from .simulation import Simulation
from .stability import elastic_spectral_radius, spectral_radius, start_vector

__all__ = ["INTEGRATORS", "Integrator", "register", "get_integrator", "nice_dt", "FractionalStepEuler", "Heun",
           "RungeKuttaChebyshev", "PartitionedChebyshev", "BackwardEuler", "SDIRK2", "NetworkNewton", "NewtonFailure",
           "COUPLINGS", "Simulation", "spectral_radius", "elastic_spectral_radius", "stable_dt", "start_vector"]
