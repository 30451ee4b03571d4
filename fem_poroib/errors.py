"""Errors that fem_poroib raises for bad input and failed runs.

A :class:`ParameterError` names the parameter, the allowed range and the value
that was given, in one line; the command-line front ends turn it into exit
status 2 with no traceback.  An :class:`InstabilityError` is raised by a run
that went unstable (exit status 3); :class:`Interrupted` by a run stopped by
SIGINT or SIGTERM after writing its checkpoint (exit status 130 or 143).
"""

__all__ = ["ParameterError", "InstabilityError", "Interrupted", "check", "is_real", "is_integer", "first_error",
           "raise_together", "collectively"]

import contextlib
import copy
import numbers
import pickle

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


def first_error(comm, error):
    """The first failing rank's error, on every rank (``error``: an exception, or None on a rank that
    succeeded; collective on ``comm`` when it has more than one rank: one small allgather).  The
    other ranks' copy of a :class:`ParameterError` says which rank it came from."""
    if comm is None or comm.size == 1:
        return error
    try:
        pickle.dumps(error)
    except Exception:  # noqa: BLE001  (an unpicklable error travels as its text)
        error = ParameterError("error", str(error))
    errors = comm.allgather(error)
    bad = [r for r, e in enumerate(errors) if e is not None]
    if not bad:
        return None
    first = errors[bad[0]]
    if bad[0] != comm.rank and isinstance(first, ParameterError):  # the same type (a FileWriteError stays one)
        first = copy.copy(first)
        ParameterError.__init__(first, first.name, f"{first.allowed} (on rank {bad[0]})", first.value)
    return first


def raise_together(comm, error):
    """Raise :func:`first_error` on every rank if any rank has an error: a rank never waits in a
    collective while another raised (collective)."""
    error = first_error(comm, error)
    if error is not None:
        raise error


@contextlib.contextmanager
def collectively(comm, name):
    """Run the block on every rank of ``comm``; if it raised on any rank, raise on every rank.

    Every rank ends the block at one small collective (:func:`raise_together`), so a failure on
    one rank only (a truncated file it alone reads, a node count it alone checks, a file only
    rank 0 writes) becomes the same one-line error everywhere instead of leaving the other ranks
    waiting in the next collective.  Our errors travel as they are, any other exception as a
    :class:`ParameterError` naming ``name``.  The block must not itself call collectives (a rank
    that failed before one would leave the others waiting in it).
    """
    error = None
    try:
        yield
    except (ParameterError, InstabilityError, Interrupted) as exc:
        error = exc
    except Exception as exc:  # noqa: BLE001  (whatever failed in the block is reported, on every rank)
        error = ParameterError(name, f"{type(exc).__name__}: {exc}")
    raise_together(comm, error)
