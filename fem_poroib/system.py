"""The immersed system: structures, the forces on them, the fluid, and every structure's velocity.

Each structure (a :class:`~fem_poroib.structures.Network` or a closed
:class:`~fem_poroib.structures.Curve`) is a :class:`Body` that moves either through the fluid
with a drag coefficient ζ,

    dX/dt = F/ζ + S* u                                       (eqs. 17, 55, 62, 63)

or with the fluid, as a classical immersed boundary (ζ = None),

    dX/dt = S* u                                             (eqs. 54, 61)

where F = F̃/w is the force density (F̃ the nodal force, w the point's quadrature weight: the
area dA of a network node, the arclength ds of a curve point).  Because every drag balances the
forces on its structure, the fluid sees the spread of all nodal forces (eqs. 37–38, 46, 50, 56):

    μ Δu − ∇p + Σ_structures S F = 0,   ∇·u = 0,

and ``S F`` is computed as the spread of the nodal forces F̃.  The system is built from what a
run contains: without a fluid no grid, transfer or Stokes solver exists (and every body must
have a drag); each force term is evaluated only if listed.

Under MPI each rank spreads its owned network nodes (curves only from rank 0) and interpolates
at its owned nodes and at every curve point, so each rank's copy of a curve moves identically.
The grid is replicated (the ranks' grids are summed) or, with ``fluid.FluidCoupling.build(...,
layout="distributed")``, cut into x-slabs, or with ``"pencils"`` into x–y pencils (points travel to
the rank whose block they touch).

Some parts of a scene are not bodies of the fluid: the adhesion points of the crawling cell
(eqs. 64–67) sit on the substrate and are updated exactly, given the network's motion over the
step (``exact`` parts, see :mod:`fem_poroib.forces.adhesion`); they carry state (checkpoints, failure
restore) but never enter the grid, and they do not limit the explicit time step.  Forces that
depend on time read the system's :class:`Clock`, which the integrators set.

A prescribed background flow u_b(X, t) (``background``, e.g. a rotating cellular flow) can be
added to every body's velocity: it carries the structures but is not a force on the fluid.

Phase timings (``timers``) are accumulated on every evaluation.
"""

import contextlib
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Optional, Protocol, Union

import numpy as np
from mpi4py import MPI

from .errors import ParameterError, check, is_real
from .structures import Structure

__all__ = ["ForceTerm", "ExactPart", "Body", "Clock", "ImmersedSystem", "PoroelasticSystem", "PHASES"]

PHASES = ("force", "spread", "stokes", "interpolate", "update")


class ForceTerm(Protocol):
    """A force on the structures (:mod:`fem_poroib.forces`).

    ``acts_on`` is the structure whose points it pushes, and ``compute()`` returns their nodal
    forces F̃ (n_owned, d); a term between two structures (links) has ``acts_on = None`` and
    returns a mapping {structure: nodal forces}.  The arrays are valid until the next call.
    """

    acts_on: Optional[Structure]

    def compute(self) -> Union[np.ndarray, Mapping]:
        ...

    def fingerprint(self) -> dict:
        """The parameters that fix the force's meaning (compared when a run restarts from a checkpoint)."""


class ExactPart(Protocol):
    """A part of the scene updated exactly over each step, given the bodies' motion (the adhesion
    points of :mod:`fem_poroib.forces.adhesion`); it carries state like a structure but never enters
    the grid.  ``t`` is the step's start; ``tau`` a stage's time into the step."""

    name: str
    distributed: bool

    @property
    def local_state(self) -> np.ndarray:
        ...

    def begin_step(self) -> None:
        ...

    def stage(self, tau: float, t: float) -> None:
        ...

    def finish_step(self, dt: float, t: float) -> None:
        ...

    def state_check(self):
        ...

    def gather_state(self):
        ...

    def restore_state(self, data, name=None, whole=True) -> None:
        ...


@dataclass
class Clock:
    """The simulated time that time-dependent forces read (set by the run loop before each step)."""

    t: float = 0.0


@dataclass
class Body:
    """A structure and how it moves: through the fluid with drag ``drag`` (ζ or ξ), or with it (None)."""

    structure: object
    drag: float = None
    name: str = None

    def __post_init__(self):
        check(self.drag is None or (is_real(self.drag) and self.drag > 0), "drag",
              "drag coefficient must be finite and > 0 (or None: moves with the fluid)", self.drag)
        self.name = self.name or self.structure.name


class ImmersedSystem:
    """Bodies + force terms (+ fluid): evaluates every body's velocity at the current state.

    ``bodies`` are :class:`Body` objects, ``forces`` :class:`ForceTerm` objects, ``exact``
    :class:`ExactPart` objects, ``fluid`` a :class:`~fem_poroib.fluid.FluidCoupling` or None.
    """

    def __init__(self, bodies, forces, fluid=None, comm=None, exact=(), clock=None, background=None):
        self.bodies = list(bodies)
        self.background = background  # a prescribed flow u_b(X, t) added to every body's velocity, or None
        self.exact = list(exact)  # parts updated exactly after each step (adhesion points)
        self.clock = clock if clock is not None else Clock()
        if not self.bodies:
            raise ParameterError("bodies", "a system needs at least one structure", None)
        names = [b.name for b in self.bodies] + [e.name for e in self.exact]
        if len(set(names)) != len(names):
            raise ParameterError("bodies", "structure names must be distinct", names)
        self.forces = list(forces)
        self.fluid = fluid
        self.comm = comm or self.bodies[0].structure.comm
        if fluid is None:
            for b in self.bodies:
                check(b.drag is not None, b.name, "without a fluid every structure needs a drag coefficient", None)
        else:
            tr = fluid.transfer
            if tr.comm is None:
                tr.comm = self.comm  # each rank spreads its own points: the grid must be summed
            elif tr.comm.size != self.comm.size:
                raise ParameterError("comm", "the fluid coupling and the structures must share one communicator")
        self._index = {id(b.structure): i for i, b in enumerate(self.bodies)}
        for term in self.forces:
            if term.acts_on is not None and id(term.acts_on) not in self._index:
                raise ParameterError("forces", f"a {type(term).__name__} acts on a structure the system does not have")
        # the body whose forces each term's compute() returns (None: a mapping {structure: forces})
        self._target = [self._index[id(t.acts_on)] if t.acts_on is not None else None for t in self.forces]
        d = self.bodies[0].structure.dim
        sizes = [b.structure.n_owned for b in self.bodies]
        self._offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        total = int(self._offsets[-1])
        self._F = np.zeros((total, d))  # nodal forces of every body, stacked
        self._V = np.zeros((total, d))
        self._X = np.zeros((total, d))
        self._Fspread = np.zeros((total, d))
        self.force = [self._F[a:b] for a, b in zip(self._offsets[:-1], self._offsets[1:])]
        self.velocity = [self._V[a:b] for a, b in zip(self._offsets[:-1], self._offsets[1:])]
        self._drag_velocity = [np.zeros_like(v) for v in self.velocity]
        inv = []
        for b in self.bodies:
            w = np.asarray(b.structure.weights, dtype=float)
            # repeated along the components: a multiply of equal shapes runs contiguously (a broadcast
            # (n, 1) one measured 7 times slower)
            inv.append(np.repeat((1.0 / (b.drag * w))[:, None], d, axis=1) if b.drag is not None else None)
        self._inv_drag_w = inv
        self._points_lost = False  # a point the transfer could not place since the last state check
        self._spreads = [bool(b.structure.spreads) for b in self.bodies]
        self.u_grid = None  # the last Eulerian velocity
        self.timers = dict.fromkeys(PHASES, 0.0)
        self.evaluations = 0  # of velocities()
        self.force_evaluations = 0  # of the forces alone (drag_velocities)

    def mobility(self, i):
        """1/(ζ w) of body ``i``'s points, (n_owned, d): its velocity per nodal force (None: moves with the fluid)."""
        return self._inv_drag_w[i]

    def body(self, name):
        for b in self.bodies:
            if b.name == name:
                return b
        raise ParameterError("structure", f"no structure named {name!r}; the scene has {[b.name for b in self.bodies]}")

    # --- forces and velocities --------------------------------------------------------------
    def body_forces(self):
        """The total nodal force F̃ on every body (a list of arrays, views into one buffer)."""
        written = [False] * len(self.bodies)  # a body's first force is copied in, the next ones added
        for term, i in zip(self.forces, self._target):
            result = term.compute()
            parts = [(self._index[id(s)], F) for s, F in result.items()] if i is None else [(i, result)]
            for j, F in parts:
                if written[j]:
                    self.force[j] += F
                else:
                    self.force[j][:] = F
                    written[j] = True
        for j, done in enumerate(written):
            if not done:
                self.force[j][:] = 0.0
        return self.force

    def forces_on(self, structure):
        """The total nodal force F̃ on one structure of the system (a view, valid until the next evaluation)."""
        return self.body_forces()[self._index[id(structure)]]

    def velocities(self):
        """dX/dt of every body at the current state (a list of arrays; valid until the next call)."""
        t = self.timers
        t0 = time.perf_counter()
        forces = self.body_forces()
        for F, V, inv in zip(forces, self.velocity, self._inv_drag_w):
            if inv is None:
                V[:] = 0.0
            else:
                np.multiply(F, inv, out=V)  # F/ζ with the density F = F̃/w
        t1 = time.perf_counter()
        t["force"] += t1 - t0
        if self.fluid is not None:
            f = self._fluid_forcing(strict=False)
            t2 = time.perf_counter()
            self.u_grid = self.fluid.stokes.solve(f)
            t3 = time.perf_counter()
            self._V += self.fluid.transfer.interpolate(self.u_grid)
            t4 = time.perf_counter()
            t["spread"] += t2 - t1
            t["stokes"] += t3 - t2
            t["interpolate"] += t4 - t3
        if self.background is not None:
            self._V += self.background(self._positions(), self.clock.t)
        self.evaluations += 1
        return self.velocity

    def drag_velocities(self, evaluate=True):
        """The part of dX/dt a body's own drag gives, F̃/(ζ w) (zero for a body without one): with
        ``evaluate`` the forces alone are computed at the current state (no fluid), else those of
        the last evaluation are used.  A list of arrays, valid until the next call."""
        t0 = time.perf_counter()
        forces = self.body_forces() if evaluate else self.force
        for F, D, inv in zip(forces, self._drag_velocity, self._inv_drag_w):
            if inv is None:
                D[:] = 0.0
            else:
                np.multiply(F, inv, out=D)
        if evaluate:
            self.timers["force"] += time.perf_counter() - t0
            self.force_evaluations += 1
        return self._drag_velocity

    def _fluid_forcing(self, strict):
        """The grid force density: every body's nodal forces F̃ spread at its points (Σ f h^d = Σ F̃),
        plus the Eulerian body force.  A point that cannot be placed (NaN, far off the grid) is an
        error with ``strict``; inside a run it contributes nothing and the next state check reports
        it (raising on one rank only would leave the others waiting)."""
        tr = self.fluid.transfer
        if not tr.set_points(self._positions(), strict=strict):
            self._points_lost = True
        f = tr.spread(self._spread_forces())
        if self.fluid.body_force is not None:
            f += self.fluid.body_force
        return f

    def _positions(self):
        for b, (a, e) in zip(self.bodies, zip(self._offsets[:-1], self._offsets[1:])):
            b.structure.positions_into(self._X[a:e])
        return self._X

    def _spread_forces(self):
        if all(self._spreads):
            return self._F
        for spreads, (a, e) in zip(self._spreads, zip(self._offsets[:-1], self._offsets[1:])):
            self._Fspread[a:e] = self._F[a:e] if spreads else 0.0
        return self._Fspread

    def apply(self, dt, velocities):
        """X ← X + Δt V for every body (the one-stage integrators' update), then the exact parts over the step."""
        t0 = time.perf_counter()
        self.begin_step()
        for b, V in zip(self.bodies, velocities):
            state = b.structure.owned_state  # a view: updated in place
            state += dt * V
            b.structure.sync()
        self.finish_step(dt)
        self.timers["update"] += time.perf_counter() - t0

    # --- hooks for multi-stage integrators ----------------------------------------------------
    def owned_states(self):
        """Every body's owned state (views): what an integrator combines between stages."""
        return [b.structure.owned_state for b in self.bodies]

    def sync(self):
        """Bring ghost copies up to date after the owned states were written."""
        for b in self.bodies:
            b.structure.sync()

    def begin_step(self):
        """Mark the start of a step for the exact parts (they see the bodies' motion over it)."""
        self._t_step = self.clock.t
        for part in self.exact:
            part.begin_step()

    def stage(self, tau):
        """Bring the exact parts to time τ into the step, given the bodies' current (stage) state."""
        for part in self.exact:
            part.stage(tau, self._t_step)

    def finish_step(self, dt):
        """Advance the exact parts over the step just taken (from the state at :meth:`begin_step`)."""
        for part in self.exact:
            part.finish_step(dt, self._t_step)

    def pressure(self):
        """Eulerian velocity and pressure for the current state (the pressure is computed on request only)."""
        if self.fluid is None:
            return None, None
        self.body_forces()
        return self.fluid.stokes.solve(self._fluid_forcing(strict=True), pressure=True)

    # --- state ----------------------------------------------------------------------------
    def state_arrays(self):
        """Every array a step changes (bodies' local states, then the exact parts'), as views."""
        return [b.structure.local_state for b in self.bodies] + [e.local_state for e in self.exact]

    def copy_state(self):
        return [a.copy() for a in self.state_arrays()]

    def set_state(self, saved):
        for a, arr in zip(self.state_arrays(), saved):
            a[:] = arr

    def state_check(self):
        """None if every structure is usable, else what is wrong (collective)."""
        if self.fluid is not None:
            lost = self._points_lost
            if self.comm.size > 1:
                lost = self.comm.allreduce(lost, op=MPI.LOR)
            self._points_lost = False
            if lost:
                return "a structure's points left the grid (NaN/Inf or beyond 1e12 box lengths)"
        for name, part in self.named_parts():
            problem = part.state_check()
            if problem is not None:
                return problem if name in problem else f"{name}: {problem}"
        return None

    def named_parts(self):
        """(name, structure or exact part) of everything that carries state, bodies first."""
        return [(b.name, b.structure) for b in self.bodies] + [(e.name, e) for e in self.exact]

    def fingerprint(self):
        """What determines the meaning of this system's state, {key: text}: the structures (kind,
        points, drag), every force term's parameters, the fluid's grid, viscosity and kernel.  A
        checkpoint carries it and a restart compares it (the grid's layout and the rank count may
        change)."""
        f = {}
        for b in self.bodies:
            s = b.structure
            f[f"{b.name}"] = f"{type(s).__name__} of {s.comm.allreduce(s.n_owned) if s.distributed else s.n_owned} " \
                f"points, drag {b.drag}"
        for k, term in enumerate(self.forces):
            on = term.acts_on.name if term.acts_on is not None else f"#{k}"
            for key, value in term.fingerprint().items():
                f[f"{type(term).__name__} on {on}: {key}"] = str(value)
        if self.fluid is not None:
            g = self.fluid.grid
            f["fluid"] = f"{g.N}^{g.dim} grid, L = {g.L!r}, mu = {self.fluid.stokes.mu!r}, " \
                f"kernel {self.fluid.transfer.kernel.name}"
        return f

    # --- timers ---------------------------------------------------------------------------
    @contextlib.contextmanager
    def untimed(self):
        """Evaluations inside this block (a stability estimate, a diagnostic) leave the phase timers
        and the evaluation count as they were."""
        timers, evaluations, forces = dict(self.timers), self.evaluations, self.force_evaluations
        try:
            yield self
        finally:
            self.timers, self.evaluations, self.force_evaluations = timers, evaluations, forces

    def reset_timers(self):
        self.timers = dict.fromkeys(PHASES, 0.0)
        self.evaluations = self.force_evaluations = 0


class PoroelasticSystem(ImmersedSystem):
    """One poroelastic network with drag ξ (+ fluid): the paper's Sec. 2–3 system, dX/dt = F/ξ + S* u."""

    def __init__(self, network, forces, xi, fluid=None, background=None):
        check(is_real(xi) and xi > 0, "xi", "network drag coefficient must be finite and > 0", xi)
        super().__init__([Body(network, xi, "network")], forces, fluid, comm=network.comm, background=background)
        self.network = network
        self.xi = float(xi)

    def nodal_forces(self):
        """Total nodal force F̃ on the owned nodes."""
        return self.body_forces()[0]

    def evaluate(self):
        """dX/dt of the owned network nodes, (n_owned, d); valid until the next call."""
        return self.velocities()[0]

    def net_force_and_torque(self):
        """Σ F̃_k and Σ X_k × F̃_k over all nodes (collective; 2-D torque is a scalar)."""
        F = self.nodal_forces()
        X = self.network.positions_into(np.empty_like(F))
        total = F.sum(axis=0)
        if self.network.dim == 2:
            torque = np.array([np.sum(X[:, 0] * F[:, 1] - X[:, 1] * F[:, 0])])
        else:
            torque = np.cross(X, F).sum(axis=0)
        comm = self.network.comm
        return comm.allreduce(total, op=MPI.SUM), comm.allreduce(torque, op=MPI.SUM)
