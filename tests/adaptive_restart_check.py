"""Run by tests/test_adaptive.py (serially and under mpirun): an error-controlled run checkpointed
mid-run and continued from the checkpoint by a new Simulation ends bit for bit where the first one does.

    python3 tests/adaptive_restart_check.py SCENE.toml FOLDER [INTEGRATOR]
"""

import sys
from pathlib import Path

import numpy as np
from mpi4py import MPI

from fem_poroib.scene import build, load_scene
from fem_poroib.stepping import Simulation

comm = MPI.COMM_WORLD
scene_path, folder = sys.argv[1], Path(sys.argv[2])
integrator = sys.argv[3] if len(sys.argv) > 3 else "rkc2"
path = str(folder / "mid.npz")


def simulation():
    built = build(load_scene(scene_path, [("time.integrator", f'"{integrator}"'), ("time.initial_layer", "0.0")]),
                  comm)
    return Simulation(built.system, integrator, rtol=1e-3, t_end=0.02)


first = simulation()
first.advance(6)
first.checkpoint(path)
first.advance(8)
final = [a.copy() for a in first.system.state_arrays()]
counts = first.control.adaptive.stats()

again = simulation()
again.restore(path)
again.advance(8)
same = all(np.array_equal(a, b) for a, b in zip(final, again.system.state_arrays()))
same = same and again.t == first.t and again.control.adaptive.stats() == counts and again.dt == first.dt
same = comm.allreduce(int(same), op=MPI.MIN)
if comm.rank == 0:
    print(f"steps {first.step_count}, t = {first.t:.6g}, rejected {counts['rejected_accuracy']}: "
          + ("identical" if same else "DIFFERENT"))
sys.exit(0 if same else 1)
