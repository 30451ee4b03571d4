"""The poroelastic system: network forces, fluid coupling, and the network velocity.

Given the current network configuration X^n, the network velocity of eq. (17) is

    dX/dt = F/ξ + S* u,   μ Δu − ∇p + S F = 0,  ∇·u = 0        (eqs. 17, 38)

where ``F = F̃/dA`` is the elastic force density and ``S F`` is computed as the spread of
the nodal forces F̃ (eq. 10 with the quadrature weights dA folded in).  The system is built
from what a run contains: without a fluid no grid, transfer or Stokes solver exists and the
network relaxes through a stationary medium (dX/dt = F/ξ).

Phase timings (``timers``) are accumulated on every evaluation; they cost a few
``perf_counter`` calls per step.
"""

import time
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from .errors import ParameterError, check

__all__ = ["FluidCoupling", "PoroelasticSystem", "PHASES"]

PHASES = ("force", "spread", "stokes", "interpolate", "update")


@dataclass
class FluidCoupling:
    """The Eulerian half of the system: a periodic grid, a Stokes solver and a delta-kernel transfer."""

    grid: object
    stokes: object
    transfer: object

    @classmethod
    def build(cls, N, mu, L=1.0, dim=2, kernel="peskin4", comm=None, fft="auto"):
        from .fluid import PeriodicGrid, StokesFFT
        from .transfer import Transfer

        grid = PeriodicGrid(N=N, dim=dim, L=L)
        return cls(grid, StokesFFT(grid, mu, backend=fft, comm=comm), Transfer(grid, kernel, comm=comm))


class PoroelasticSystem:
    """Network + forces (+ fluid): evaluates the network velocity dX/dt at the current state."""

    def __init__(self, network, forces, xi, fluid=None):
        check(xi > 0, "xi", "network drag coefficient must be > 0", xi)
        self.network = network
        self.forces = list(forces)
        self.xi = float(xi)
        self.fluid = fluid
        if fluid is not None:
            tr = fluid.transfer
            if tr.comm is None:
                tr.comm = network.comm  # each rank spreads its own nodes: the grid must be summed
            elif tr.comm.size != network.comm.size:
                raise ParameterError("comm", "the fluid coupling and the network must share one communicator")
        d = network.dim
        n = network.n_owned
        self.force = np.zeros((n, d))  # nodal forces F̃ (owned)
        self.velocity = np.zeros((n, d))
        self._X = np.zeros((n, d))
        self._inv_xi_dA = (1.0 / (self.xi * network.dA))[:, None]
        self.u_grid = None  # last Eulerian velocity
        self.timers = dict.fromkeys(PHASES, 0.0)
        self.evaluations = 0

    def nodal_forces(self):
        """Total nodal force F̃ on the owned nodes (sum over the force terms)."""
        if len(self.forces) == 1:
            return self.forces[0].compute()  # the term's own buffer: no copy
        F = self.force
        F[:] = 0.0
        for term in self.forces:
            F += term.compute()
        return F

    def evaluate(self):
        """dX/dt at the current network state, (n_owned, d); valid until the next call."""
        t = self.timers
        t0 = time.perf_counter()
        Ft = self.nodal_forces()
        V = self.velocity
        np.multiply(Ft, self._inv_xi_dA, out=V)  # F/ξ with the density F = F̃/dA
        t1 = time.perf_counter()
        t["force"] += t1 - t0
        if self.fluid is not None:
            tr = self.fluid.transfer
            tr.set_points(self.network.positions_into(self._X))
            f = tr.spread(Ft)  # the nodal force F̃ is spread, so Σ f h^d = Σ F̃
            t2 = time.perf_counter()
            self.u_grid = self.fluid.stokes.solve(f)
            t3 = time.perf_counter()
            V += tr.interpolate(self.u_grid)
            t4 = time.perf_counter()
            t["spread"] += t2 - t1
            t["stokes"] += t3 - t2
            t["interpolate"] += t4 - t3
        self.evaluations += 1
        return V

    def pressure(self):
        """Eulerian velocity and pressure for the current state (computes the pressure on request only)."""
        if self.fluid is None:
            return None, None
        tr = self.fluid.transfer
        tr.set_points(self.network.positions_into(self._X))
        return self.fluid.stokes.solve(tr.spread(self.nodal_forces()), pressure=True)

    def net_force_and_torque(self):
        """Σ F̃_k and Σ X_k × F̃_k over all nodes (collective; 2-D torque is a scalar)."""
        F = self.nodal_forces()
        X = self.network.positions_into(self._X)
        total = F.sum(axis=0)
        if self.network.dim == 2:
            torque = np.array([np.sum(X[:, 0] * F[:, 1] - X[:, 1] * F[:, 0])])
        else:
            torque = np.cross(X, F).sum(axis=0)
        comm = self.network.comm
        return comm.allreduce(total, op=MPI.SUM), comm.allreduce(torque, op=MPI.SUM)

    def spectral_radius(self, iterations=200, rtol=1e-4, min_iterations=20):
        """Largest |eigenvalue| of the linearised map q ↦ dX/dt at the current state (collective).

        Power iteration on central finite differences of :meth:`evaluate`, stopped when the
        estimate changes by less than ``rtol`` between iterations (after ``min_iterations``); the
        start vector is a fixed function of the reference coordinates, so every partition starts
        alike, and the stopping test uses reduced (global) quantities, so every rank stops together.
        The state is restored afterwards.  Used to choose a stable explicit time step.
        """
        net = self.network
        q0 = net.q_local.copy()
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow shows as lam = inf: the caller refuses it
            lam = self._power_iteration(q0, iterations, rtol, min_iterations)
        net.q_local[:] = q0
        self.reset_timers()
        return lam

    def _power_iteration(self, q0, iterations, rtol, min_iterations):
        net = self.network
        comm = net.comm
        s = net.s
        v = np.stack([np.sin(997.0 * s[:, 0] + 577.0 * s[:, 1] + 1.3 * c) for c in range(net.dim)], axis=1)
        if net.dim == 3:
            v += np.sin(773.0 * s[:, 2])[:, None]
        scale = np.sqrt(net.reference_volume / max(net.n_global, 1))  # a typical edge length
        lam = 0.0
        for it in range(iterations):
            vmax = comm.allreduce(float(np.abs(v).max()) if v.size else 0.0, op=MPI.MAX)
            v /= vmax
            norm_v = np.sqrt(comm.allreduce(float(np.sum(v * v)), op=MPI.SUM))
            eps = 1e-7 * scale
            net.q_owned[:] = q0[: net.n_owned] + eps * v
            net.update_ghosts()
            Vp = self.evaluate().copy()
            net.q_owned[:] = q0[: net.n_owned] - eps * v
            net.update_ghosts()
            Jv = (Vp - self.evaluate()) / (2 * eps)
            previous = lam
            lam = np.sqrt(comm.allreduce(float(np.sum(Jv * Jv)), op=MPI.SUM)) / norm_v
            v = Jv
            if not np.isfinite(lam) or (it >= min_iterations and abs(lam - previous) <= rtol * lam):
                break
        return lam

    def reset_timers(self):
        self.timers = dict.fromkeys(PHASES, 0.0)
        self.evaluations = 0
