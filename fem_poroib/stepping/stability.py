"""Stability estimates: the spectral radius ρ of the linearised system, and of the network alone.

Forward Euler is stable on a real negative spectrum for Δt ρ < 2; the other explicit schemes
declare their limit as a function of ρ (:meth:`~fem_poroib.stepping.schemes.Integrator.stability_limit`).
Two estimates:

* :func:`spectral_radius`: the whole system (network, fluid, curves, links), by power
  iteration on central finite differences of its velocities;
* :func:`elastic_spectral_radius`: the network's elasticity through its own drag, the largest
  eigenvalue of (ξW)⁻¹K with K the energy's UFL Hessian (dolfinx) and W the lumped mass.

Both start from :func:`start_vector`, a fixed function of the reference coordinates, so every
partition starts alike, and stop on reduced (global) quantities, so every rank stops together.
"""

import math

import numpy as np
from mpi4py import MPI

from .. import compat

__all__ = ["start_vector", "spectral_radius", "spectral_radius_and_vector", "elastic_spectral_radius"]


def start_vector(s):
    """(n, d) start vector of the power iterations at reference coordinates ``s`` (n, d)."""
    v = np.stack([np.sin(997.0 * s[:, 0] + 577.0 * s[:, 1] + 1.3 * c) for c in range(s.shape[1])], axis=1)
    if s.shape[1] == 3:
        v += np.sin(773.0 * s[:, 2])[:, None]
    return v


def spectral_radius(system, iterations=200, rtol=1e-4, min_iterations=20):
    """Largest |eigenvalue| of the linearised map (positions ↦ velocities) at the current state.

    Power iteration on central finite differences of ``system.velocities()``, stopped when the
    estimate changes by less than ``rtol`` between iterations (after ``min_iterations``)
    (collective).  The state and the phase timers are as they were afterwards.
    """
    return spectral_radius_and_vector(system, iterations=iterations, rtol=rtol, min_iterations=min_iterations)[0]


def spectral_radius_and_vector(system, start=None, iterations=200, rtol=1e-4, min_iterations=20, velocities=None):
    """:func:`spectral_radius` and the last iterate (one array per body), from :func:`start_vector`
    or from ``start`` (the vector of an earlier estimate: a warm start needs few iterations).
    ``velocities``: the map to linearise, a function of the current state returning one array per
    body (default ``system.velocities``; rkc2-split's forcing is a part of it)."""
    saved = system.copy_state()
    with system.untimed(), np.errstate(over="ignore", invalid="ignore"):  # overflow: lam = inf, refused by callers
        lam, v = _power_iteration(system, iterations, rtol, min_iterations, start, velocities or system.velocities)
    system.set_state(saved)
    system.sync()
    return lam, v


def _power_iteration(system, iterations, rtol, min_iterations, start, velocities):
    comm = system.comm
    bodies = system.bodies
    counted = [bool(b.structure.counts_in_norms) for b in bodies]
    owned0 = [b.structure.owned_state.copy() for b in bodies]
    v = [start_vector(b.structure.s[: b.structure.n_owned]) for b in bodies] if start is None else \
        [vb.copy() for vb in start]
    scale = min(b.structure.spacing for b in bodies)  # the finest typical point spacing

    def reduce_sum(arrays):
        return comm.allreduce(sum(float(np.sum(a * a)) for a, c in zip(arrays, counted) if c), op=MPI.SUM)

    def set_positions(sign, eps):
        for b, q0, vb in zip(bodies, owned0, v):
            b.structure.owned_state[:] = q0 + sign * eps * vb
            b.structure.sync()

    lam = 0.0
    for it in range(iterations):
        vmax = max((float(np.abs(vb).max()) for vb in v if vb.size), default=0.0)
        vmax = comm.allreduce(vmax, op=MPI.MAX)
        v = [vb / vmax for vb in v]
        norm_v = np.sqrt(reduce_sum(v))
        eps = 1e-7 * scale
        set_positions(+1.0, eps)
        Vp = [x.copy() for x in velocities()]
        set_positions(-1.0, eps)
        Jv = [(a - b) / (2 * eps) for a, b in zip(Vp, velocities())]
        previous = lam
        lam = np.sqrt(reduce_sum(Jv)) / norm_v
        v = Jv
        if not np.isfinite(lam) or lam == 0.0 or (it >= min_iterations and abs(lam - previous) <= rtol * lam):
            break  # (lam = 0: the map vanishes on the iterate; there is nothing to iterate)
    return lam, v


def elastic_spectral_radius(network, force, drag, iterations=500, rtol=1e-5):
    """Largest eigenvalue of the network operator (ξ W)⁻¹ K: K = d²E/dq² the energy's UFL Hessian
    assembled by dolfinx, W the lumped mass (the nodal areas).  2/λ is forward Euler's limit from the
    network's elasticity through its own drag (the fluid ignored).

    Power iteration with the Rayleigh quotient on the symmetric D^{-1/2} K D^{-1/2}, D = ξ W,
    stopped when the quotient changes by less than ``rtol`` (collective).
    """
    A = compat.create_matrix(force.stiffness_form())
    compat.assemble_matrix_into(A, force.stiffness_form())
    comm = network.comm
    d = network.dim
    scale = 1.0 / np.sqrt(np.repeat(drag * np.asarray(network.dA, dtype=float), d))
    v = start_vector(network.s).ravel()
    x, y = A.createVecRight(), A.createVecLeft()

    def norm(a):
        return math.sqrt(comm.allreduce(float(np.dot(a, a)), op=MPI.SUM))

    lam = 0.0
    for it in range(iterations):
        v /= norm(v)
        x.array[:] = scale * v
        A.mult(x, y)
        w = scale * y.array
        previous, lam = lam, comm.allreduce(float(np.dot(v, w)), op=MPI.SUM)
        v = w
        if it > 10 and abs(lam - previous) <= rtol * abs(lam):
            break
    A.destroy()
    return lam
