"""Errors that fem_poroib raises for bad input and failed runs.

A :class:`ParameterError` names the parameter, the allowed range and the value
that was given, in one line; the command-line front ends turn it into exit
status 2 with no traceback.  An :class:`InstabilityError` is raised by a run
that went unstable (exit status 3); :class:`Interrupted` by a run stopped by
SIGINT or SIGTERM after writing its checkpoint (exit status 130 or 143).
"""

__all__ = ["ParameterError", "InstabilityError", "Interrupted", "check", "is_real", "is_integer"]

import numbers

import numpy as np


class ParameterError(ValueError):
    """A parameter outside its allowed range: ``ParameterError("dt", "must be > 0", -1)``."""

    def __init__(self, name, allowed, value=None):
        self.name = name
        self.allowed = allowed
        self.value = value
        msg = f"{name}: {allowed}"
        if value is not None:
            msg += f" (got {value!r})"
        super().__init__(msg)

    def __reduce__(self):  # picklable, so rank 0 can broadcast it to the others
        return (type(self), (self.name, self.allowed, self.value))


class InstabilityError(RuntimeError):
    """A run that produced NaN/Inf or an inverted element; the message says where and why."""


class Interrupted(RuntimeError):
    """A run stopped by a signal after writing a checkpoint; the message says where, ``status`` is
    the exit status (130 for SIGINT, 143 for SIGTERM: 128 + the signal number)."""

    def __init__(self, message, status=130):
        super().__init__(message)
        self.status = int(status)

    def __reduce__(self):
        return (type(self), (str(self), self.status))


def check(condition, name, allowed, value=None):
    """Raise :class:`ParameterError` unless ``condition`` holds."""
    if not condition:
        raise ParameterError(name, allowed, value)


def is_real(v):
    """A finite real number (not a bool)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and bool(np.isfinite(v))


def is_integer(v):
    """An integer (not a bool)."""
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)
