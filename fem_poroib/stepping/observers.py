"""Observers of a run: callables that the loop calls with the simulation as it advances.

An observer is due every ``steps`` steps, or every ``every`` of simulated time (at t = 0, every,
2 every, ...).  In a fixed-step run, or with ``dense_output=False``, a step ends at each such time,
as if the caller had advanced to it, and the run's results are those of ``advance_to`` the sample
times one by one.  In an error-controlled run the observer is shown the state at its time read
from the step's interpolant (:mod:`~fem_poroib.stepping.dense`), and sampling changes no step.  Both kinds are called
after the state is checked, so an observer never sees a state the guard would refuse, and in the
order they were added.  Like Dedalus' evaluator handlers (``sim_dt``, ``iter``), they let a script
measure a run without writing its own loop::

    history = []
    sim.observe(lambda s: history.append((s.t, s.system.network.q_owned.max())), every=0.01)
    sim.advance_to(1.0)
"""

import math

from ..errors import check, is_integer, is_real

__all__ = ["Observer", "Observers"]


class Observer:
    """``callback(sim)`` every ``steps`` steps or every ``every`` of simulated time (one of the two)."""

    def __init__(self, callback, every=None, steps=None):
        check(callable(callback), "observer", "must be callable with the simulation", callback)
        check((every is None) != (steps is None), "observer", "give every (simulated time) or steps, not both",
              (every, steps))
        check(every is None or (is_real(every) and every > 0), "every", "must be a finite simulated time > 0", every)
        check(steps is None or (is_integer(steps) and steps >= 1), "steps", "must be a whole number >= 1", steps)
        self.callback = callback
        self.every = None if every is None else float(every)
        self.steps = None if steps is None else int(steps)
        self._k = None  # by time: the index of the next multiple of ``every`` due

    def next_time(self, t):
        """The next multiple of ``every`` due, at or after ``t`` (inf for an observer by steps)."""
        if self.every is None:
            return math.inf
        if self._k is None or self._k * self.every < t - 1e-9 * self.every:  # the first call, or after a restart
            self._k = math.ceil(t / self.every - 1e-9)
        return self._k * self.every

    def due_at(self, t):
        """True (and the next multiple becomes due) if ``t`` is this observer's time, to rounding."""
        if self.every is None or abs(self.next_time(t) - t) > 1e-9 * self.every:
            return False
        self._k += 1
        return True


class Observers:
    """The observers of one simulation."""

    def __init__(self):
        self.all = []

    def add(self, callback, every=None, steps=None):
        observer = Observer(callback, every, steps)
        self.all.append(observer)
        return observer

    def next_time(self, t):
        """The next simulated time at which an observer by time is due (inf if none)."""
        return min((o.next_time(t) for o in self.all), default=math.inf)

    def steps_due(self, step):
        return any(o.steps is not None and step % o.steps == 0 for o in self.all)

    def call_steps(self, sim):
        for o in self.all:
            if o.steps is not None and sim.step_count % o.steps == 0:
                o.callback(sim)

    def call_time(self, sim):
        """Call the observers by time due at the simulation's time (to rounding)."""
        for o in self.all:
            if o.due_at(sim.t):
                o.callback(sim)
