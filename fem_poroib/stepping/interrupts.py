"""Interrupts: a signal asks every rank to stop at the same step.

Inside :meth:`Interrupts.catching` a SIGINT (Ctrl-C) only sets a flag; every
:data:`Interrupts.EVERY` steps the ranks agree on it (one small reduction), so that all of them
stop at the same step and the collectives of the checkpoint that follows do not hang.
"""

import contextlib
import signal
import threading

from mpi4py import MPI

__all__ = ["Interrupts"]


class Interrupts:
    """The interrupt flag of a run and the ranks' common look at it."""

    EVERY = 10  # steps between the ranks' common look at the flag

    def __init__(self, comm):
        self.comm = comm
        self.flag = False

    @contextlib.contextmanager
    def catching(self):
        """Within this block SIGINT sets the flag instead of raising KeyboardInterrupt."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = signal.getsignal(signal.SIGINT)

        def handler(signum, frame):
            self.flag = True

        signal.signal(signal.SIGINT, handler)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)

    def agreed(self, step):
        """True, on every rank, if some rank was interrupted (looked at every EVERY steps; collective)."""
        if step % self.EVERY:
            return False
        flag = self.flag
        if self.comm.size > 1:  # every rank stops at the same step, or the collectives would hang
            flag = self.comm.allreduce(flag, op=MPI.LOR)
        return flag
