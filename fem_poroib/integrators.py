"""Time integrators for the poroelastic system, in a registry, and the run loop.

An integrator advances every structure by one step of size Δt using only the system's
``velocities()`` (dX/dt of eqs. 17, 54, 55) and ``apply()``.  Each carries its stability
limit for a linear problem whose Jacobian has spectral radius ρ (used to pick a default Δt)
and a citation.  ``Simulation`` owns the clock, the stability checks and the failure report.
"""

import contextlib
import math
import signal
import threading
import time

import numpy as np
from mpi4py import MPI

from .errors import InstabilityError, Interrupted, ParameterError, check, is_integer, is_real
from . import checkpoint as checkpoints

_INTERRUPT_CHECK = 10  # steps between the ranks' common look at the interrupt flag

__all__ = ["Integrator", "FractionalStepEuler", "Heun", "RungeKuttaChebyshev", "INTEGRATORS", "get_integrator", "nice_dt", "Simulation"]


class Integrator:
    name = None
    citation = None

    def __init__(self, system):
        self.system = system

    def stability_limit(self, rho):
        raise NotImplementedError

    def step(self, dt):
        raise NotImplementedError


class FractionalStepEuler(Integrator):
    """The paper's fractional step (Sec. 2.4): forces → spread → Stokes → interpolate →
    X^{n+1} = X^n + Δt (F/ξ + U), eq. (39); forward Euler, stable for Δt ρ < 2."""

    name = "explicit-euler"
    citation = "Strychalski, Copos, Lewis, Guy, J. Comput. Phys. 282 (2015), Sec. 2.4, eq. 39"

    def stability_limit(self, rho):
        return 2.0 / rho

    def step(self, dt):
        self.system.apply(dt, self.system.velocities())


class Heun(Integrator):
    """Heun's method (explicit trapezoid, the two-stage strong-stability-preserving RK2):
    X* = Xⁿ + Δt V(Xⁿ, tⁿ),  Xⁿ⁺¹ = Xⁿ + Δt/2 (V(Xⁿ, tⁿ) + V(X*, tⁿ⁺¹)).  Second order, two
    evaluations per step, stable for Δt ρ ≤ 2 on a real negative spectrum (as explicit Euler)."""

    name = "heun"
    citation = "Shu & Osher, J. Comput. Phys. 77 (1988); Gottlieb, Shu & Tadmor, SIAM Rev. 43 (2001)"

    def stability_limit(self, rho):
        return 2.0 / rho

    def step(self, dt):
        system = self.system
        clock = system.clock
        t0 = time.perf_counter()
        X0 = [x.copy() for x in system.owned_states()]
        system.begin_step()
        system.timers["update"] += time.perf_counter() - t0
        V0 = [v.copy() for v in system.velocities()]
        t1 = time.perf_counter()
        for x, v in zip(system.owned_states(), V0):
            x += dt * v
        system.sync()
        t_start = clock.t
        clock.t = t_start + dt
        system.stage(dt)
        system.timers["update"] += time.perf_counter() - t1
        V1 = system.velocities()
        t2 = time.perf_counter()
        for x, x0, v0, v1 in zip(system.owned_states(), X0, V0, V1):
            np.add(v0, v1, out=v0)
            v0 *= 0.5 * dt
            np.add(x0, v0, out=x)
        system.sync()
        clock.t = t_start
        system.finish_step(dt)
        system.timers["update"] += time.perf_counter() - t2


def chebyshev(s, w):
    """T_j(w), T_j'(w), T_j''(w) for j = 0..s (three-term recurrences)."""
    T, dT, d2T = np.zeros(s + 1), np.zeros(s + 1), np.zeros(s + 1)
    T[0], T[1], dT[1] = 1.0, w, 1.0
    for j in range(2, s + 1):
        T[j] = 2 * w * T[j - 1] - T[j - 2]
        dT[j] = 2 * T[j - 1] + 2 * w * dT[j - 1] - dT[j - 2]
        d2T[j] = 4 * dT[j - 1] + 2 * w * d2T[j - 1] - d2T[j - 2]
    return T, dT, d2T


def rkc_coefficients(s, damping=2.0 / 13.0):
    """The s-stage second-order Runge–Kutta–Chebyshev scheme (Sommeijer, Shampine & Verwer 1998).

    Returns (mu, nu, mu_t, gamma_t, c, beta): stage j (2 ≤ j ≤ s) is
    Yⱼ = (1 − μⱼ − νⱼ) Y₀ + μⱼ Yⱼ₋₁ + νⱼ Yⱼ₋₂ + μ̃ⱼ Δt F(Yⱼ₋₁, tⁿ + cⱼ₋₁Δt) + γ̃ⱼ Δt F(Y₀, tⁿ),
    Y₁ = Y₀ + μ̃₁ Δt F(Y₀, tⁿ); β is the length of the real stability interval [−β, 0]
    (≈ 0.653 s² with the damping ε = 2/13).
    """
    check(is_integer(s) and s >= 2, "stages", "the second-order Chebyshev scheme needs at least 2 stages", s)
    w0 = 1.0 + damping / s**2
    T, dT, d2T = chebyshev(s, w0)
    w1 = dT[s] / d2T[s]
    b = np.empty(s + 1)
    b[2:] = d2T[2:] / dT[2:] ** 2
    b[0] = b[1] = b[2]
    a = 1.0 - b * T
    c = np.empty(s + 1)
    c[2:] = w1 * d2T[2:] / dT[2:]
    c[1] = c[2] / dT[2]
    c[0] = 0.0
    mu, nu, mu_t, gamma_t = (np.zeros(s + 1) for _ in range(4))
    mu_t[1] = b[1] * w1
    for j in range(2, s + 1):
        mu[j] = 2 * w0 * b[j] / b[j - 1]
        nu[j] = -b[j] / b[j - 2]
        mu_t[j] = 2 * w1 * b[j] / b[j - 1]
        gamma_t[j] = -a[j - 1] * mu_t[j]
    return mu, nu, mu_t, gamma_t, c, (1.0 + w0) / w1


class RungeKuttaChebyshev(Integrator):
    """Second-order Runge–Kutta–Chebyshev (RKC2): an explicit scheme whose real stability interval
    grows as the square of its stage count, for stiff dissipative problems.

    The linearised poroelastic system has a real non-positive spectrum (mobility times stiffness:
    the drags and the Stokes operator S*GS are symmetric positive semi-definite, the stiffness is
    the energy's Hessian), which is the case these schemes are built for: with s stages a step may
    be ≈ 0.65 s² / ρ long for s force evaluations, against 2/ρ for one with explicit Euler.  The
    stage count follows from Δt and the spectral radius ρ (``prepare``), with a margin, unless
    given.  Exact parts (adhesion points) are advanced once per step over the bodies' motion from
    the step's start to its end, as with explicit Euler.
    """

    name = "rkc2"
    citation = "Sommeijer, Shampine & Verwer, J. Comput. Appl. Math. 88 (1998); Verwer, J. Comput. Phys. 201 (2004)"
    margin = 0.8  # the stages give Δt ρ ≤ margin · β(s)

    def __init__(self, system, stages=None, damping=2.0 / 13.0):
        super().__init__(system)
        self.damping = damping
        self.stages = None
        self.fixed = stages is not None  # given stages are kept; else they follow Δt ρ
        if stages is not None:
            self.set_stages(stages)

    def set_stages(self, s):
        self.mu, self.nu, self.mu_t, self.gamma_t, self.c, self.beta = rkc_coefficients(s, self.damping)
        self.stages = int(s)

    def stages_for(self, dt, rho):
        """The fewest stages (≥ 2) whose stability interval covers Δt ρ with the margin."""
        need = dt * rho / self.margin
        s = max(2, math.ceil(math.sqrt(need / 0.65)) - 1)
        while rkc_coefficients(s, self.damping)[-1] < need:
            s += 1
        return s

    def prepare(self, dt, rho, fixed=False):
        """Choose the stages for Δt and ρ (unless given at construction: ``fixed``); True if they changed."""
        if fixed and self.stages is not None:
            return False
        s = self.stages_for(dt, rho)
        if s == self.stages:
            return False
        self.set_stages(s)
        return True

    def state(self):
        """What a checkpoint must hold to continue identically: the stage count."""
        return {"stages": self.stages}

    def set_state(self, data):
        if "stages" in data:
            self.set_stages(int(data["stages"]))

    def stability_limit(self, rho):
        check(self.stages is not None, "dt", "rkc2 takes its stage count from the time step: give dt (or stages)",
              None)
        return self.beta / rho

    def step(self, dt):
        check(self.stages is not None, "stages", "rkc2 has no stage count yet (Simulation calls prepare)", None)
        system = self.system
        clock = system.clock
        timers = system.timers
        t_start = clock.t
        tick = time.perf_counter()
        states = system.owned_states()
        Y0 = [x.copy() for x in states]
        system.begin_step()
        timers["update"] += time.perf_counter() - tick
        F0 = [v.copy() for v in system.velocities()]
        tick = time.perf_counter()
        prev2 = [y.copy() for y in Y0]  # Yⱼ₋₂
        prev1 = [y0 + (self.mu_t[1] * dt) * f0 for y0, f0 in zip(Y0, F0)]  # Yⱼ₋₁ = Y₁
        for x, y in zip(states, prev1):
            x[:] = y
        system.sync()
        timers["update"] += time.perf_counter() - tick
        for j in range(2, self.stages + 1):
            clock.t = t_start + self.c[j - 1] * dt
            system.stage(self.c[j - 1] * dt)
            F = system.velocities()
            tick = time.perf_counter()
            mu, nu = self.mu[j], self.nu[j]
            a0, b1, b2 = 1.0 - mu - nu, self.mu_t[j] * dt, self.gamma_t[j] * dt
            for i, x in enumerate(states):
                new = prev2[i]  # overwritten with Yⱼ
                new *= nu
                new += mu * prev1[i]
                new += a0 * Y0[i]
                new += b1 * F[i]
                new += b2 * F0[i]
                prev2[i], prev1[i] = prev1[i], new
                x[:] = new
            system.sync()
            timers["update"] += time.perf_counter() - tick
        clock.t = t_start
        system.finish_step(dt)


from .implicit import SDIRK2, BackwardEuler, NewtonFailure  # noqa: E402  (Newton on the UFL Hessian)

INTEGRATORS = {cls.name: cls for cls in (FractionalStepEuler, Heun, RungeKuttaChebyshev, BackwardEuler, SDIRK2)}


def get_integrator(name):
    if name not in INTEGRATORS:
        raise ParameterError("integrator", f"must be one of {', '.join(INTEGRATORS)}", name)
    return INTEGRATORS[name]


def nice_dt(dt_max):
    """The largest value of the form {1, 1.25, 2, 2.5, 4, 5, 8}·10^k not above ``dt_max``.

    A thousand times its decade is a whole number of such steps (8·10^k · 125 = 10^(k+3)), so
    report times that are round numbers are whole numbers of steps; and rounding-level
    differences in the estimate (serial against parallel runs) change the choice only if the
    estimate sits within rounding of one of these values.  At most a factor 1.6 below ``dt_max``.
    """
    check(dt_max > 0 and math.isfinite(dt_max), "dt", "estimated stable time step must be finite and > 0", dt_max)
    k = math.floor(math.log10(dt_max))
    for m in (8.0, 5.0, 4.0, 2.5, 2.0, 1.25):
        if m * 10.0**k <= dt_max * (1 + 1e-12):
            return m * 10.0**k
    return 10.0**k  # 1·10^k <= dt_max by the choice of k


class Simulation:
    """Advance a system with an integrator: the clock, stability checks, checkpoints and interrupts.

    Every step is checked for NaN/Inf and inverted elements.  On failure the state before the bad
    step is restored and written to ``failure_path`` (a checkpoint, so a run can restart from it
    with a smaller dt) and an :class:`InstabilityError` names the step, the time, the likely cause
    and the largest stable Δt estimated at the last good state.

    Checkpoints (``checkpoint(path)``, or every ``checkpoint_every`` steps to ``checkpoint_path``)
    hold the whole state: every structure's positions (a network's displacement of every node, in
    input-mesh order; a curve's points), the step,
    the time, Δt and the integrator; :meth:`restore` continues from one exactly as if the run had
    not stopped (explicit Euler carries no other state).  A ``.npz`` path is gathered on rank 0, a
    ``.ckpt`` path is a folder every rank writes its own part into (:mod:`fem_poroib.checkpoint`);
    both are written atomically, so a run killed at any moment leaves the last checkpoint readable.  Inside ``with sim.interruptible():``
    a SIGINT (Ctrl-C) makes every rank stop at the same step, write a checkpoint and raise
    :class:`Interrupted`.
    """

    def __init__(self, system, integrator="explicit-euler", dt=None, safety=0.5, failure_path=None,
                 metadata=None, checkpoint_path=None, checkpoint_every=0, progress_every=0.0, check_every=1,
                 initial_layer=0.0, adapt_every=0.0):
        self.system = system
        if isinstance(integrator, str):
            integrator = get_integrator(integrator)
        self.integrator = integrator(system) if isinstance(integrator, type) else integrator  # name, class or object
        self.step_count = 0
        self.steps_run = 0  # steps taken by this object (not restored ones): what the timers cover
        self.t0 = 0.0
        self.failure_path = failure_path
        self.metadata = dict(metadata or {})  # written into every checkpoint
        check(is_integer(checkpoint_every) and checkpoint_every >= 0, "checkpoint-every",
              "must be a whole number of steps >= 0", checkpoint_every)
        check(checkpoint_every == 0 or checkpoint_path is not None, "checkpoint",
              "a checkpoint file is needed to checkpoint every few steps", checkpoint_path)
        check(is_real(progress_every) and progress_every >= 0, "progress",
              "seconds between progress lines must be finite and >= 0 (0: none)", progress_every)
        check(is_integer(check_every) and check_every >= 1, "check-every",
              "must be a whole number of steps >= 1", check_every)
        check(is_real(initial_layer) and initial_layer >= 0, "initial_layer",
              "must be a simulated time >= 0 (0: none)", initial_layer)
        check(is_real(adapt_every) and adapt_every >= 0, "adapt_every",
              "must be a simulated time >= 0 (0: dt and the stages are chosen once)", adapt_every)
        self.initial_layer = float(initial_layer)
        self.check_every = int(check_every)
        self.checkpoint_path = checkpoint_path
        self.checkpoint_every = int(checkpoint_every)
        self.progress_every = float(progress_every)
        self.t_end = None  # for the progress line's time left
        self.wall = 0.0
        self._interrupt = False
        self._progress_mark = None  # (wall time, step) of the last progress line
        check(0 < safety <= 1, "safety", "fraction of the stable time step must be in (0, 1]", safety)
        problem = system.state_check()
        check(problem is None, "initial state", "structures must start finite, with no inverted element", problem)
        self.dt_stable = None
        self.rho = None  # spectral radius of the linearised system, when estimated
        self.safety = float(safety)
        self.auto_dt = dt is None  # an explicit scheme's dt from the limit: adapted as the state changes
        self._n0 = 0  # the step at which the current dt began (t = t0 + (step_count - n0) dt)
        if dt is None:
            check(not getattr(self.integrator, "implicit", False), "dt",
                  f"auto is a safety factor of the explicit limit; the implicit {self.integrator.name} has none: "
                  "give a number", "auto")
            self.dt_stable = self.estimate_stable_dt()
            check(0.0 < self.dt_stable < math.inf, "dt",
                  "could not estimate a stable time step (check the moduli, drag and viscosity, or give dt)",
                  self.dt_stable)
            dt = nice_dt(safety * self.dt_stable)
        check(is_real(dt) and dt > 0, "dt", "time step must be finite and > 0", dt)
        self.dt = float(dt)
        if hasattr(self.integrator, "prepare"):  # a scheme whose stages follow from Δt ρ
            if self.rho is None:
                self.rho = self.system.spectral_radius()
            check(0.0 < self.rho < math.inf, "dt", "could not estimate the spectral radius the stages need",
                  self.rho)
            self.integrator.prepare(self.dt, self.rho, fixed=getattr(self.integrator, "fixed", False))
        # re-estimate ρ every adapt_every of simulated time, as the state stiffens or relaxes: rkc2
        # re-chooses its stages, an explicit scheme whose dt came from the limit re-chooses dt
        adapts = hasattr(self.integrator, "prepare") or self.auto_dt
        self._adapt_time = float(adapt_every) if adapts else 0.0
        self.adapt_every = max(1, round(adapt_every / self.dt)) if adapt_every and adapts else 0  # in steps
        self.dt_changes = []  # (t, old dt, new dt) of every adaptation of dt
        self._layer_substeps = None
        self._prev = system.copy_state()  # the last checked state, at step _prev_step
        self._prev_step = 0
        self.warm_up()

    def warm_up(self):
        """Compile and touch every kernel of a step once, outside the timed loop; the state is unchanged."""
        self.system.velocities()
        self.system.state_check()
        self.system.reset_timers()

    def ms_per_step(self):
        """Milliseconds per step in each phase of the system's timers, over the steps this object took."""
        return {k: 1e3 * v / max(self.steps_run, 1) for k, v in self.system.timers.items()}

    @property
    def t(self):
        return self.t0 + (self.step_count - self._n0) * self.dt

    def _layer_step(self, dt):
        """A step inside the initial layer: explicit Euler substeps at 0.8 of its stable step.

        Forces that switch on at t = 0 (the crawling cell's contraction) excite the fastest modes;
        a scheme that damps them only weakly (rkc2) or at large Δt carries the error of that layer
        for the rest of the run.  Inside ``initial_layer`` each step is cut into Euler substeps
        below 2/ρ (ρ estimated once at the start), which resolves the layer.
        """
        system = self.system
        if self._layer_substeps is None:
            if self.rho is None:
                self.rho = self._spectral_radius()
            self._layer_substeps = max(1, math.ceil(dt * self.rho / (0.8 * 2.0)))
        m = self._layer_substeps
        t0 = system.clock.t
        for k in range(m):
            system.clock.t = t0 + k * dt / m
            system.apply(dt / m, system.velocities())
        system.clock.t = t0

    def _adapt(self):
        """Re-estimate ρ at the current state (timers untouched); rkc2 picks its stages, an auto dt
        is re-chosen when the limit has moved enough that another round value fits (a change of dt
        restarts the time origin: t = t0 + (steps since) dt)."""
        self.rho = self._spectral_radius()
        if hasattr(self.integrator, "prepare"):
            self.integrator.prepare(self.dt, self.rho, fixed=getattr(self.integrator, "fixed", False))
            return
        self.dt_stable = self.integrator.stability_limit(self.rho)
        new = nice_dt(self.safety * self.dt_stable)
        if new != self.dt:
            self.dt_changes.append((self.t, self.dt, new))
            self.t0, self._n0, self.dt = self.t, self.step_count, new
            self.adapt_every = max(1, round(self._adapt_time / new))

    def _spectral_radius(self):
        """ρ at the current state, leaving the phase timers of the run as they were."""
        timers, evaluations = dict(self.system.timers), self.system.evaluations
        rho = self.system.spectral_radius()
        self.system.timers, self.system.evaluations = timers, evaluations
        return rho

    def estimate_stable_dt(self):
        self.rho = self.system.spectral_radius()
        return self.integrator.stability_limit(self.rho)

    # --- stepping ---------------------------------------------------------------------------
    def advance(self, n_steps, _until_dt_changes=False):
        """Take ``n_steps`` steps; the time spent is added to ``wall`` (the stepping loop alone)."""
        system = self.system
        comm = system.comm
        prev = self._prev
        arrays = system.state_arrays()
        step = self.integrator.step
        every = self.check_every
        t_start = time.perf_counter()
        if self._progress_mark is None:
            self._progress_mark = (t_start, self.step_count)
        n_steps = int(n_steps)
        for i in range(n_steps):
            t = self.t
            system.clock.t = t
            if t < self.initial_layer - 1e-9 * self.dt:
                self._layer_step(self.dt)
            else:
                if self.adapt_every and (self.step_count - self._n0) % self.adapt_every == 0 \
                        and self.step_count > self._n0:
                    if self._prev_step != self.step_count:  # adapt from a checked state only
                        self._check_and_keep(prev, arrays, t_start)
                    dt_before = self.dt
                    self._adapt()
                    if _until_dt_changes and self.dt != dt_before:
                        break  # advance_to recounts the steps left with the new dt
                try:
                    step(self.dt)
                except NewtonFailure as exc:  # raised on every rank together (its norms are global)
                    self.step_count += 1
                    self.wall += time.perf_counter() - t_start
                    self._fail(str(exc))
            self.step_count += 1
            self.steps_run += 1
            checkpoint_due = self.checkpoint_every and self.step_count % self.checkpoint_every == 0
            interrupted = self.step_count % _INTERRUPT_CHECK == 0 and self._interrupted(comm)
            if (self.step_count - self._prev_step >= every or i == n_steps - 1 or checkpoint_due
                    or interrupted):  # nothing unchecked is ever written or handed back
                self._check_and_keep(prev, arrays, t_start)
            if checkpoint_due:
                t_io = time.perf_counter()
                self.checkpoint(self.checkpoint_path)
                t_start += time.perf_counter() - t_io  # writing is not stepping: keep it out of wall
            if interrupted:
                self.wall += time.perf_counter() - t_start
                path = self.checkpoint_path or self.failure_path
                if path is not None:
                    self.checkpoint(path)
                raise Interrupted(f"interrupted at step {self.step_count} (t = {self.t:.6g}); "
                                  + (f"checkpoint written to {path}" if path else "no checkpoint file given"))
            if self.progress_every:
                now = time.perf_counter()
                since, steps_then = self._progress_mark
                if now - since >= self.progress_every:
                    self._progress(now - since, self.step_count - steps_then)
                    self._progress_mark = (now, self.step_count)
        system.clock.t = self.t
        self.wall += time.perf_counter() - t_start

    def _check_and_keep(self, prev, arrays, t_start):
        """Check the state (collective); fail back to the kept one, or keep this one as the last good."""
        problem = self.system.state_check()
        if problem is not None:
            self.wall += time.perf_counter() - t_start
            self._fail(problem)
        for saved, current in zip(prev, arrays):
            saved[:] = current
        self._prev_step = self.step_count

    def advance_to(self, t_target):
        """Step to the step nearest ``t_target`` (``t`` says where the run is)."""
        n = round((t_target - self.t) / self.dt)
        check(n >= 0, "t", f"target time must not be before the current time {self.t}", t_target)
        while n > 0:
            self.advance(n, _until_dt_changes=True)
            n = round((t_target - self.t) / self.dt)

    def _progress(self, seconds, steps):
        if self.system.comm.rank != 0 or steps <= 0:
            return
        rate = steps / seconds
        line = f"t = {self.t:.6g}"
        if self.t_end:
            left = max(self.t_end - self.t, 0.0) / self.dt / rate
            line += f" of {self.t_end:g} ({100 * self.t / self.t_end:.1f}%), {rate:.0f} steps/s, about {left:.0f} s left"
        else:
            line += f", {rate:.0f} steps/s"
        print(line, flush=True)

    # --- interrupts -------------------------------------------------------------------------
    @contextlib.contextmanager
    def interruptible(self):
        """Within this block SIGINT stops the run cleanly at the next common check (every few steps)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.getsignal(signal.SIGINT)

        def handler(signum, frame):
            self._interrupt = True

        signal.signal(signal.SIGINT, handler)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)

    def _interrupted(self, comm):
        flag = self._interrupt
        if comm.size > 1:  # every rank stops at the same step, or the collectives would hang
            flag = comm.allreduce(flag, op=MPI.LOR)
        return flag

    # --- checkpoints ------------------------------------------------------------------------
    def checkpoint(self, path, **extra):
        """Write the whole state to ``path`` (collective): ``.npz`` gathered on rank 0, ``.ckpt`` per rank.

        Both are written atomically (:mod:`fem_poroib.checkpoint`).
        """
        integrator_state = getattr(self.integrator, "state", dict)()
        scalars = dict(t=self.t, t0=self.t0, steps=self.step_count, steps0=self._n0, dt=self.dt,
                       integrator=self.integrator.name,
                       **{f"integrator__{k}": v for k, v in integrator_state.items()}, **self.metadata, **extra)
        return checkpoints.save(self.system, path, scalars)

    def restore(self, path):
        """Continue from a checkpoint written by :meth:`checkpoint` (collective; any number of ranks)."""
        data, restore_system = checkpoints.load(self.system, path)
        if str(data["integrator"]) != self.integrator.name:
            raise ParameterError("restart", f"the checkpoint was written by integrator {data['integrator']}, "
                                 f"not {self.integrator.name}", str(path))
        restore_system()
        if hasattr(self.integrator, "set_state"):
            prefix = "integrator__"
            self.integrator.set_state({k[len(prefix):]: v for k, v in data.items() if k.startswith(prefix)})
        self.dt = float(data["dt"])
        self.t0 = float(data["t0"])
        self.step_count = int(data["steps"])
        self._n0 = int(data["steps0"]) if "steps0" in data else 0
        if self.adapt_every:
            self.adapt_every = max(1, round(self._adapt_time / self.dt))
        self.system.clock.t = self.t
        self._prev = self.system.copy_state()
        self._prev_step = self.step_count

    # --- failure ----------------------------------------------------------------------------
    @staticmethod
    def _culprit(bad, good):
        """'; the force that grew most: ...' from the force sizes at the bad and the last good state."""
        growth = {}
        for label, size in bad.items():
            before = good.get(label, 0.0)
            growth[label] = math.inf if not math.isfinite(size) else size / before if before > 0 else \
                (math.inf if size > 0 else 0.0)
        if not growth or max(growth.values()) <= 1.0:
            return ""
        label = max(growth, key=lambda k: (growth[k], bad[k]))
        size = bad[label]
        how = "NaN/Inf" if not math.isfinite(size) else f"largest nodal force {size:.3g}, {growth[label]:.3g} times " \
            "its value at the last good state"
        return f"; the force that grew most: {label} ({how})"

    def _fail(self, what):
        bad_step, bad_t = self.step_count, self.t
        first_unchecked = self._prev_step + 1
        bad_sizes = self.system.force_sizes()
        self.system.set_state(self._prev)
        self.system.sync()
        self.step_count = self._prev_step
        culprit = self._culprit(bad_sizes, self.system.force_sizes())
        where = "not written (no output file given)"
        if self.failure_path is not None:
            self.checkpoint(self.failure_path)
            where = str(self.failure_path)
        try:
            limit = self.estimate_stable_dt()
            dt_est = f"{limit:.3g}" if math.isfinite(limit) else \
                "none from the network (implicit); the explicit fluid part is not estimated"
        except Exception:  # the last good state may itself be nearly singular
            dt_est = "unknown"
        raise InstabilityError(
            f"unstable at step {bad_step} (t = {bad_t:.6g})"
            + (f" (found by the check every {self.check_every} steps; step {first_unchecked - 1} was the last "
               "checked good one)" if bad_step > first_unchecked else "")
            + f": {what}{culprit}; likely cause: time step dt = {self.dt:.3g} "
            f"above the stability limit (estimated largest stable dt at the last good state: {dt_est}) "
            f"or a force too large for the mesh; last good state (step {self.step_count}, t = {self.t:.6g}): {where}"
        )
