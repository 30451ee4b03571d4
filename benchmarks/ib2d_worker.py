"""Run IB2d's own driver on one case and save what ``benchmarks/ib2d.py`` measures of it.

A script of its own, needing only numpy (and what IB2d needs: numba, matplotlib), so that IB2d can run
in an interpreter of its own (``ib2d.py --python``): the case folder holds IB2d's input files, the IB2d
folder is pyIB2d/IBM_Blackbox.  IB2d's numba kernel is compiled for both memory layouts it is called
with before the clock starts; the clock runs from the first step's first move (its half step) to the
driver's end; the final points are the return of the last move (the last step's full step).

    python ib2d_worker.py CASE_DIR IB2D_BLACKBOX OUT.npz
"""

import argparse
import contextlib
import os
import sys
from time import perf_counter

import numpy as np


def run(case_dir, blackbox, out):
    os.chdir(case_dir)
    sys.path.insert(0, os.path.abspath(blackbox))
    with open("ib2d_stdout.log", "w") as log, contextlib.redirect_stdout(log):
        import IBM_Driver as Driver
        import Supp
        from please_Initialize_Simulation import please_Initialize_Simulation

        params = please_Initialize_Simulation()
        Supp.give_Delta_Kernel(np.full((3, 16), 0.3), 0.1)  # compiled for both layouts it is called with
        Supp.give_Delta_Kernel(np.asfortranarray(np.full((3, 4), 0.3)), 0.1)
        move, calls, starts, last = Driver.please_Move_Lagrangian_Point_Positions, [0], [], {}

        def timed_move(*a, **kw):
            if calls[0] % 2 == 0:  # each step's first call: its half-step move
                starts.append(perf_counter())
            calls[0] += 1
            last["xy"] = move(*a, **kw)
            return last["xy"]

        Driver.please_Move_Lagrangian_Point_Positions = timed_move
        Driver.main(*params)
        end = perf_counter()
    X = np.column_stack([np.asarray(c, dtype=float) for c in last["xy"]])
    import numba

    np.savez(out, X=X, wall=end - starts[0], steps=len(starts), numpy=np.__version__, numba=numba.__version__,
             python=sys.version.split()[0])


def main(argv=None):
    parser = argparse.ArgumentParser(prog="ib2d_worker.py", description=__doc__.splitlines()[0])
    parser.add_argument("case_dir")
    parser.add_argument("blackbox")
    parser.add_argument("out")
    args = parser.parse_args(argv)
    run(args.case_dir, args.blackbox, os.path.abspath(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
