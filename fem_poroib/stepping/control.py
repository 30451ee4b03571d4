"""Step control: Δt and everything that follows from it.

:class:`StepControl` chooses Δt (given, or a round value below a safety factor of the explicit
limit estimated by power iteration), re-estimates the spectral radius ρ every ``adapt_every``
of simulated time (an automatic Δt is re-chosen, rkc2 re-chooses its stages), resolves the
initial layer with forward-Euler substeps, and keeps the clock: t(n) = t₀ + (n − n₀) Δt, whose
origin (t₀, n₀) moves whenever Δt changes.  With a tolerance (``rtol``) Δt is the error
controller's instead (:class:`~fem_poroib.stepping.adaptive.AdaptiveStepper`, ``adaptive``) and
the origin moves after every step.
"""

import math

from ..errors import check, is_real
from .adaptive import AdaptiveStepper
from .schemes import nice_dt
from .stability import spectral_radius

__all__ = ["StepControl"]


class StepControl:
    """Δt, its adaptation, the stages that follow from Δt ρ, the initial layer and the clock."""

    def __init__(self, system, integrator, dt=None, safety=0.5, adapt_every=0.0, initial_layer=0.0, rtol=None,
                 atol=None, time_scale=1.0):
        check(is_real(initial_layer) and initial_layer >= 0, "initial_layer",
              "must be a simulated time >= 0 (0: none)", initial_layer)
        check(rtol is not None or atol is None, "atol", "an absolute tolerance needs rtol too", atol)
        check(is_real(adapt_every) and adapt_every >= 0, "adapt_every",
              "must be a simulated time >= 0 (0: dt and the stages are chosen once)", adapt_every)
        check(0 < safety <= 1, "safety", "fraction of the stable time step must be in (0, 1]", safety)
        self.system, self.integrator = system, integrator
        self.safety = float(safety)
        self.initial_layer = float(initial_layer)
        self.rho = None  # spectral radius of the linearised system, when estimated
        self.dt_stable = None
        self.auto = dt is None  # an explicit scheme's dt from the limit: adapted as the state changes
        self.t0, self.n0 = 0.0, 0  # the clock's origin: t = t0 + (step - n0) dt
        self.changes = []  # (t, old dt, new dt) of every adaptation of dt
        self.adaptive = None
        if rtol is not None:
            check(not initial_layer, "initial_layer", "with a tolerance the error controller resolves the initial "
                  "layer: give rtol or initial_layer, not both", initial_layer)
            check(dt is None or (is_real(dt) and dt > 0), "dt", "a first time step must be finite and > 0", dt)
            self.adaptive = AdaptiveStepper(system, integrator, rtol, atol, dt, time_scale)
            self.auto = False
            self.dt, self.rho = self.adaptive.dt, self.adaptive.rho
            self.adapt_time, self.adapt_steps, self._layer_substeps = 0.0, 0, None
            return
        if dt is None:
            check(not integrator.implicit, "dt",
                  f"auto is a safety factor of the explicit limit; the implicit {integrator.name} has none: "
                  "give a number", "auto")
            self.dt_stable = self.stable_dt()
            check(0.0 < self.dt_stable < math.inf, "dt",
                  "could not estimate a stable time step (check the moduli, drag and viscosity, or give dt)",
                  self.dt_stable)
            dt = nice_dt(safety * self.dt_stable)
        check(is_real(dt) and dt > 0, "dt", "time step must be finite and > 0", dt)
        self.dt = float(dt)
        if integrator.uses_spectral_radius:  # a scheme whose stages follow from Δt ρ
            if self.rho is None:
                self.rho = spectral_radius(system)
            check(0.0 < self.rho < math.inf, "dt", "could not estimate the spectral radius the stages need", self.rho)
            integrator.prepare(self.dt, self.rho)
        limit = integrator.step_limit()
        check(self.dt <= limit, "dt", f"{integrator.name} takes a part of the system explicitly that limits dt to "
              f"{limit:.3g} here", self.dt)
        adapts = integrator.uses_spectral_radius or self.auto
        self.adapt_time = float(adapt_every) if adapts else 0.0
        self.adapt_steps = self._steps(self.adapt_time)
        self._layer_substeps = None

    def _steps(self, interval):
        return max(1, round(interval / self.dt)) if interval else 0

    def time(self, step):
        """The simulated time at step ``step``."""
        return self.t0 + (step - self.n0) * self.dt

    def stable_dt(self):
        """The integrator's stability limit at the current state (ρ re-estimated, timers untouched)."""
        self.rho = spectral_radius(self.system)
        return self.integrator.stability_limit(self.rho)

    def shift_origin(self, t, step):
        """Move the clock's origin: step ``step`` is at time ``t`` (after a step of another length)."""
        self.t0, self.n0 = float(t), int(step)
        self.adapt_steps = self._steps(self.adapt_time)

    # --- adaptation ---------------------------------------------------------------------------
    def adapt_due(self, step):
        return bool(self.adapt_steps) and step > self.n0 and (step - self.n0) % self.adapt_steps == 0

    def adapt(self, step):
        """Re-estimate ρ at the current state; rkc2 picks its stages, an automatic Δt is re-chosen
        when the limit has moved enough that another round value fits.  True if Δt changed (the
        clock's origin then moves to this step)."""
        self.rho = spectral_radius(self.system)
        if self.integrator.uses_spectral_radius:
            self.integrator.prepare(self.dt, self.rho)
            return False
        self.dt_stable = self.integrator.stability_limit(self.rho)
        new = nice_dt(self.safety * self.dt_stable)
        if new == self.dt:
            return False
        t = self.time(step)
        self.changes.append((t, self.dt, new))
        self.dt = new
        self.shift_origin(t, step)
        return True

    # --- the initial layer ----------------------------------------------------------------------
    def in_layer(self, t):
        return t < self.initial_layer - 1e-9 * self.dt

    def layer_step(self, dt=None):
        """A step inside the initial layer: explicit Euler substeps at 0.8 of its stable step.

        Forces that switch on at t = 0 (the crawling cell's contraction) excite the fastest modes;
        a scheme that damps them only weakly (rkc2) or at large Δt carries the error of that layer
        for the rest of the run.  Inside ``initial_layer`` each step is cut into Euler substeps
        below 2/ρ (ρ estimated once, at the first such step), which resolves the layer.
        """
        system, dt = self.system, self.dt if dt is None else dt
        if self._layer_substeps is None:
            if self.rho is None:
                self.rho = spectral_radius(system)
            self._layer_substeps = max(1, math.ceil(dt * self.rho / (0.8 * 2.0)))
        m = self._layer_substeps
        t0 = system.clock.t
        for k in range(m):
            system.clock.t = t0 + k * dt / m
            system.apply(dt / m, system.velocities())
        system.clock.t = t0

    # --- checkpoints ------------------------------------------------------------------------------
    def state(self):
        return {"t0": self.t0, "steps0": self.n0, "dt": self.dt, **(self.adaptive.state() if self.adaptive else {})}

    def set_state(self, data):
        self.dt = float(data["dt"])
        self.t0 = float(data["t0"])
        self.n0 = int(data["steps0"]) if "steps0" in data else 0
        self.adapt_steps = self._steps(self.adapt_time)
        if self.adaptive:
            self.adaptive.dt = self.dt
            self.adaptive.set_state(data)
            self.dt, self.rho = self.adaptive.dt, self.adaptive.rho
