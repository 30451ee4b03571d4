"""Step control: Δt and everything that follows from it.

:class:`StepControl` chooses Δt (given, or a round value below a safety factor of the explicit
limit estimated by power iteration), re-estimates the spectral radius ρ every ``adapt_every``
of simulated time (an automatic Δt is re-chosen, rkc2 re-chooses its stages), resolves the
initial layer with forward-Euler substeps, and keeps the clock: t(n) = t₀ + (n − n₀) Δt, whose
origin (t₀, n₀) moves whenever Δt changes.  With a tolerance (``rtol``) Δt is the error
controller's instead (:class:`~fem_poroib.stepping.adaptive.AdaptiveStepper`, ``adaptive``) and
the origin moves after every step.

Two refusals before any step: a given Δt above an explicit scheme's limit (estimated by power
iteration at the state the run starts from; ``allow_unstable_dt`` runs it anyway, for a study of
the limit itself), and a run of more than :data:`MAX_STEPS` steps, whether its Δt was given or
set by the estimate (then the message names what makes the system stiff).
"""

import math

from ..errors import InstabilityError, ParameterError, check, is_real
from .adaptive import AdaptiveStepper
from .guard import force_sizes
from .implicit import NewtonFailure
from .schemes import nice_dt
from .stability import spectral_radius, spectral_radius_and_vector

__all__ = ["StepControl", "ToleranceFailure", "MAX_STEPS", "STABLE_MARGIN"]

MAX_STEPS = 10**9  # a fixed-step run of more steps than this is refused before it starts
# A given Δt is refused above (1 + STABLE_MARGIN) times the estimated limit: the estimate is the
# limit of the linearisation to about 1% (the bisection of docs/performance.md finds the measured
# limit 0.99-1.01 of it on the undeformed cases); the margin keeps a step chosen at the limit itself.
STABLE_MARGIN = 0.02


class ToleranceFailure(InstabilityError):
    """An error-controlled step that cannot meet its tolerance (raised on every rank together); the
    loop adds where the last good state went."""


class StepControl:
    """Δt, its adaptation, the stages that follow from Δt ρ, the initial layer and the clock."""

    def __init__(self, system, integrator, dt=None, safety=0.5, adapt_every=0.0, initial_layer=0.0, rtol=None,
                 atol=None, t_end=None, allow_unstable_dt=False):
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
        self.dt_stable = None  # the estimated limit an automatic dt was chosen from
        self.limit_at_start = None  # the estimated limit of a fixed-step explicit run, at the state it starts from
        self.allow_unstable_dt = bool(allow_unstable_dt)
        self.auto = dt is None  # an explicit scheme's dt from the limit: adapted as the state changes
        self.given = dt is not None  # the caller's dt (a restart replaces the checkpoint's with it)
        self.t0, self.n0 = 0.0, 0  # the clock's origin: t = t0 + (step - n0) dt
        self.changes = []  # (t, old dt, new dt) of every adaptation of dt
        self.adaptive = None
        if rtol is not None:
            check(not initial_layer, "initial_layer", "with a tolerance the error controller resolves the initial "
                  "layer: give rtol or initial_layer, not both", initial_layer)
            check(dt is None or (is_real(dt) and dt > 0), "dt", "a first time step must be finite and > 0", dt)
            self.adaptive = AdaptiveStepper(system, integrator, rtol, atol, dt, 1.0 if t_end is None else t_end)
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
        if self.given:
            self.check_stable()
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
        if t_end is not None:
            self.check_steps(0.0, t_end)

    # --- refusals before the run ---------------------------------------------------------------
    @property
    def explicit_limited(self):
        """True for a fixed-step explicit scheme with a stability limit (not rkc2, which takes its
        stages from Δt ρ, nor an implicit scheme)."""
        return self.adaptive is None and not self.integrator.implicit and not self.integrator.uses_spectral_radius

    def check_stable(self, where="initial"):
        """Refuse a given Δt above the explicit limit estimated at the current state (``where``: how
        the message names that state), unless ``allow_unstable_dt``; the estimate is kept in
        ``limit_at_start``."""
        if not self.explicit_limited:
            return
        limit = self.stable_dt()
        self.limit_at_start = limit
        if self.allow_unstable_dt or not math.isfinite(limit) or self.dt <= limit * (1 + STABLE_MARGIN):
            return
        raise ParameterError("dt", f"must be at most {limit:.3g}, {self.integrator.name}'s stability limit estimated "
                             f"at the {where} state (auto, a tolerance or an implicit integrator stay stable; "
                             "--allow-unstable-dt runs it anyway)", float(f"{self.dt:.6g}"))

    def check_steps(self, t_from, t_to, name="dt"):
        """Refuse a fixed-step run from ``t_from`` to ``t_to`` of more than :data:`MAX_STEPS` steps, as
        a bad ``name`` (its dt, or the target time ``t`` of a call), and for an automatic Δt with what
        makes the system stiff."""
        if self.adaptive is not None or not (is_real(t_to) and is_real(t_from)):
            return
        steps = (t_to - t_from) / self.dt
        if steps <= MAX_STEPS:
            return
        if self.auto:
            raise ParameterError("dt", f"auto gives {self.dt:.3g} (below {self.safety:g} of the estimated stable "
                                 f"{self.dt_stable:.3g}), {steps:.3g} steps to t = {t_to:.6g}, more than "
                                 f"{MAX_STEPS:.0e}; the stiffness is {stiffness_cause(self.system, self.rho)}: a "
                                 "shorter time, other parameters, or an implicit integrator or a tolerance, which it "
                                 "does not limit", "auto")
        span = f"{steps:.3g} steps of dt = {self.dt:.3g} from t = {t_from:.6g} to {t_to:.6g}"
        raise ParameterError(name, f"{span}, more than {MAX_STEPS:.0e}: a larger dt or a shorter time",
                             float(f"{t_to if name == 't' else self.dt:.6g}"))

    def _steps(self, interval):
        return max(1, round(interval / self.dt)) if interval else 0

    def time(self, step):
        """The simulated time at step ``step``."""
        return self.t0 + (step - self.n0) * self.dt

    def stable_dt(self):
        """The integrator's stability limit at the current state (ρ re-estimated, timers untouched)."""
        self.rho = spectral_radius(self.system)
        return self.integrator.stability_limit(self.rho)

    def fall_back(self, t, step):
        """The run went back to its last good state, step ``step`` at time ``t`` (after a failed check)."""
        self.shift_origin(t, step)  # steps of varying length: the kept time
        if self.adaptive is not None:
            self.adaptive.start = None  # the velocities were of the bad state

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

    # --- the step plan: what one step of the loop is ---------------------------------------------
    def take_step(self, step, t, dt=None, t_stop=None, before_adapting=None, stop_if_dt_changes=False):
        """Take the loop's step ``step`` from time ``t`` (collective); False if it did not step because
        Δt changed at an adaptation and ``stop_if_dt_changes`` (the caller recounts its steps).

        The plan, in order: with a tolerance, attempts until one is accepted (the last one ending at
        ``t_stop``); a step ``dt`` shorter than Δt (to an end time between two steps, not adapted);
        inside the initial layer, forward-Euler substeps; otherwise, when due, an adaptation from a
        checked state (``before_adapting()`` checks it), then the integrator's step of Δt."""
        if self.adaptive is not None:
            self._attempt(step, t, t_stop)
        elif dt is not None:
            self.layer_step(dt) if self.in_layer(t) else self.integrator.step(dt)
            self.shift_origin(t + dt, step + 1)
        elif self.in_layer(t):
            self.layer_step()
        else:
            if self.adapt_due(step):
                before_adapting()
                if self.adapt(step) and stop_if_dt_changes:
                    return False
            self.integrator.step(self.dt)
        return True

    def _attempt(self, step, t, t_stop):
        """Attempt steps from ``t`` until one meets the tolerance; a rejected one is undone exactly.
        A :class:`ToleranceFailure` if Δt falls below the floor without meeting it."""
        stepper, system = self.adaptive, self.system
        while True:
            dt, clipped = stepper.trial(t, t_stop)
            if dt < stepper.floor and not clipped:  # creeping: as good as not moving
                stepper.smallest_tried = min(stepper.smallest_tried, dt)
                raise ToleranceFailure(self._tolerance_failure(step, t, math.nan, None))
            stepper.save()
            failure = None
            start = stepper.start
            try:
                errors, end = self.integrator.attempt(dt, start)
            except NewtonFailure as exc:  # raised on every rank together: a rejection, retried at a shorter step
                errors, end, failure = None, None, str(exc)
            system.clock.t = t
            err, problem = stepper.judge(errors, failure)
            if problem is None and err <= 1.0:
                stepper.accept(dt, err, end, clipped, t, start)
                self.shift_origin(t + dt, step + 1)
                self.dt, self.rho = stepper.dt, stepper.rho
                return
            if not stepper.reject(dt, err, problem, solver_failed=failure is not None):
                raise ToleranceFailure(self._tolerance_failure(step, t, err, problem))

    def _tolerance_failure(self, step, t, err, problem):
        stepper = self.adaptive
        sizes = force_sizes(self.system)
        largest = max(sizes, key=sizes.get) if sizes else "none"
        return (f"the tolerance (rtol {stepper.norm.rtol:.3g}, atol {stepper.norm.atol:.3g}) cannot be met at step "
                f"{step} (t = {t:.6g}): dt fell to {stepper.smallest_tried:.3g} "
                + (f"with the state unusable ({problem})" if problem else
                   f"with the error norm still {err:.3g}" if math.isfinite(err) else
                   f"(below {stepper.floor:.3g}, 1e-9 of the run's time)")
                + f"; the largest force: {largest} ({sizes.get(largest, 0.0):.3g})")

    def likely_cause(self):
        """What probably made a run unstable, as a phrase, from the stable Δt estimated at the current
        (last good) state and at the start of the run, where that was estimated and differs by more
        than a factor 2 (a state already growing unstably has a spectrum of its own): Δt above them,
        or, with Δt below both, a force too large for the mesh."""
        try:
            limit = self.stable_dt()
        except Exception:  # the last good state may itself be nearly singular
            limit = math.nan
        if math.isinf(limit):
            return (f"likely cause: time step dt = {self.dt:.3g} too long for the explicit fluid part (not estimated; "
                    "the network's implicit part has no limit) or a force too large for the mesh")
        here = f"{limit:.3g} at the last good state" if math.isfinite(limit) else "unknown at the last good state"
        start, when = (self.limit_at_start, "at the start") if self.limit_at_start is not None else \
            (self.dt_stable, "where dt was last chosen")
        if start is not None and math.isfinite(start) and not (math.isfinite(limit) and 0.5 <= limit / start <= 2):
            here = f"{start:.3g} {when}, {here}"
        known = [x for x in (limit, start) if x is not None and math.isfinite(x)]
        if known and self.dt <= min(known) * (1 + STABLE_MARGIN):
            return (f"likely cause: a force too large for the mesh or a state beyond what the model holds (dt = "
                    f"{self.dt:.3g} is below the estimated largest stable dt, {here})")
        return (f"likely cause: time step dt = {self.dt:.3g} above the stability limit (estimated largest stable dt "
                f"{here}) or a force too large for the mesh")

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
        return {"t0": self.t0, "steps0": self.n0, "dt": self.dt, "dt_auto": int(self.auto),
                **(self.adaptive.state() if self.adaptive else {})}

    def restart(self, data):
        """Continue from a checkpoint's ``data`` (:meth:`set_state`), except for what this run was
        given: its own Δt (a fixed step, or an error-controlled run's first trial step) and
        tolerances replace the checkpoint's, and an automatic Δt replaces a checkpoint's given one
        (chosen at the restored state).  A fixed step is then checked against the explicit limit at
        the restored state.  Returns one line per replacement (empty: the checkpoint's settings)."""
        own_dt, lines = self.dt, []
        checkpoint_dt = float(data["dt"])
        self.set_state(data)
        if self.adaptive is not None:
            norm = self.adaptive.norm
            for key, mine in (("rtol", norm.rtol), ("atol", norm.atol)):
                theirs = float(data.get(f"adaptive_{key}", math.nan))
                if math.isfinite(theirs) and not math.isclose(theirs, mine, rel_tol=1e-12):
                    lines.append(f"{key} {mine:.3g} (this run's) replaces the checkpoint's {theirs:.3g}")
            first = float(data.get("adaptive_first_dt", own_dt))  # the first step the checkpoint's run was given
            if self.given and own_dt != first:  # (a scene's own first dt, the same in both runs, is no change)
                lines.append(f"the first dt tried {own_dt:.3g} (given) replaces the checkpoint's proposal "
                             f"{self.adaptive.dt:.3g}")
                self.adaptive.dt = self.dt = own_dt
            return lines
        t, step = self.time(int(data["steps"])), int(data["steps"])
        if self.given and own_dt != checkpoint_dt:
            lines.append(f"dt {own_dt:.3g} (given) replaces the checkpoint's {checkpoint_dt:.3g}")
            self.dt = own_dt
        elif self.auto and "dt_auto" in data and not int(data["dt_auto"]):
            self.dt_stable = self.stable_dt()
            self.dt = nice_dt(self.safety * self.dt_stable)
            lines.append(f"dt {self.dt:.3g} (auto: below {self.safety:g} of the stable {self.dt_stable:.3g} estimated "
                         f"at the restored state) replaces the checkpoint's given {checkpoint_dt:.3g}")
        if self.dt != checkpoint_dt:
            self.shift_origin(t, step)
            if self.integrator.uses_spectral_radius:
                self.rho = spectral_radius(self.system)
                self.integrator.prepare(self.dt, self.rho)
                limit = self.integrator.step_limit()
                check(self.dt <= limit, "dt", f"{self.integrator.name} takes a part of the system explicitly that "
                      f"limits dt to {limit:.3g} at the restored state", self.dt)
        if self.given:
            self.check_stable("restored")
        return lines

    def set_state(self, data):
        self.dt = float(data["dt"])
        self.t0 = float(data["t0"])
        self.n0 = int(data["steps0"]) if "steps0" in data else 0
        self.adapt_steps = self._steps(self.adapt_time)
        if self.adaptive:
            self.adaptive.dt = self.dt
            self.adaptive.set_state(data)
            self.dt, self.rho = self.adaptive.dt, self.adaptive.rho


def stiffness_cause(system, rho):
    """What sets the spectral radius ``rho`` of ``system``, as a phrase: the structures' forces
    against their own drag (when the forces alone, without the fluid, give most of it), else the
    fluid's motion; with the parameters of what it names (collective)."""
    def number(text):
        try:
            return f"{float(text):.3g}"
        except ValueError:
            return text

    fingerprint = system.fingerprint()
    forces = [f"{k.split(': ', 1)[-1]} = {number(v)}" for k, v in fingerprint.items() if ": " in k]
    drags = [f"{b.name} drag {b.drag}" for b in system.bodies if b.drag is not None]
    own = 0.0
    if drags:
        own = spectral_radius_and_vector(system, velocities=system.drag_velocities)[0]
    if own >= 0.5 * rho:
        return f"the structures' forces against their drag ({', '.join(forces + drags)})"
    return f"the fluid's response to the forces ({fingerprint.get('fluid', 'no fluid')}; {', '.join(forces)})"
