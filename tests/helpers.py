"""Helpers shared by the tests: a central-difference force check, a demo launcher, a run's own lines
on stderr, a folder's files, the end of a started run, tiny scenes (a network alone; a cell with a fluid)."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def tiny_network(radius, boundary_points):
    """A scene's [networks.cell] table: a small linear disk at the centre of the unit box."""
    return f"""[networks.cell]
center = [0.5, 0.5]
model = "linear"
mu_E = 1.0
lambda_E = 1.0
drag = 1.0
radius = {radius}
boundary_points = {boundary_points}
"""


# A network alone, dragged (no fluid): two steps of 0.0005 to its t_end
TINY = 'name = "tiny"\n' + tiny_network(0.3, 16) + "[time]\nt_end = 0.001\ndt = 0.0005\n"
# A cell in a few milliseconds a step: a network, its membrane, a 16^2 fluid; 20 steps to its t_end
TINY_CELL = """name = "tiny cell"
[fluid]
N = 16
L = 1.0
mu = 1.0
""" + tiny_network(0.25, 24) + """[curves.membrane]
boundary_of = "cell"
motion = "fluid"
tension = { gamma = 0.1, k = 1.0 }
[[links]]
a = "membrane"
b = "cell"
k = 10.0
[time]
t_end = 0.005
dt = 0.00025
"""


def max_force_error(energy, positions, forces, nodes, eps=1e-6):
    """max over the given nodes and components of |−(E(x + ε) − E(x − ε))/2ε − F|, relative to max |F|.

    ``positions`` is the array the energy reads (perturbed in place and restored), ``forces`` the
    nodal forces claimed to be −∂E/∂positions.
    """
    worst = 0.0
    for k in nodes:
        for c in range(positions.shape[1]):
            positions[k, c] += eps
            Ep = energy()
            positions[k, c] -= 2 * eps
            Em = energy()
            positions[k, c] += eps
            worst = max(worst, abs(-(Ep - Em) / (2 * eps) - forces[k, c]))
    return worst / np.abs(forces).max()


def launch(args, nproc=1, timeout=600, oversubscribe=False):
    """Run ``python ARGS`` from the repository root (under ``mpirun -n nproc`` if nproc > 1; more ranks
    than cores only with ``oversubscribe``)."""
    cmd = [sys.executable, *map(str, args)]
    if nproc > 1:
        cmd = ["mpirun", "-n", str(nproc), *(["--oversubscribe"] if oversubscribe else []), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


_IN_ONE_PROCESS = r"""
import contextlib, io, json, os, sys, traceback
from fem_poroib.cli import load_script, run_main
mains = {}
for path, argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            if path not in mains:
                if path == "fem-poroib":  # the command line's own entry
                    from fem_poroib.cli import main as cli_main
                    mains[path] = cli_main
                else:
                    mains[path] = load_script(path).main
            run_main(mains[path], argv, prog=os.path.basename(path))
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except Exception:  # the script would not load: its traceback, as its own process would print it
            traceback.print_exc()
            code = 1
    print("in_one_process:", json.dumps([code, out.getvalue(), err.getvalue()]), flush=True)
"""


def in_one_process(calls, timeout=300):
    """``python SCRIPT ARGS`` (``fem-poroib ARGS`` for ``SCRIPT = "fem-poroib"``) for each (script, argument
    list) of ``calls``, all in one process (each a process of its own would import dolfinx anew, seconds
    each): each script's ``main`` through ``run_main``, as its own ``__main__`` calls it, so a call's exit
    status and output are those of a process of its own.  One result (``returncode``, ``stdout``,
    ``stderr``) per call made; fewer if the process died before the end."""
    calls = [[str(script), [str(a) for a in args]] for script, args in calls]
    r = subprocess.run([sys.executable, "-c", _IN_ONE_PROCESS, json.dumps(calls)], capture_output=True, text=True,
                       timeout=timeout, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    # (read from marked lines: a library writing to the process's own stdout, below Python's, cannot shift them)
    lines = [line.split(" ", 1)[1] for line in r.stdout.splitlines() if line.startswith("in_one_process: ")]
    return [subprocess.CompletedProcess(args, code, out, err)
            for (_, args), (code, out, err) in zip(calls, map(json.loads, lines))]


def launch_each(script, cases, timeout=300):
    """:func:`in_one_process` of ``script`` with each argument list of ``cases``, every case made; the first
    case is also run as a process of its own and must agree (the real exit and output)."""
    results = in_one_process([(script, args) for args in cases], timeout)
    assert len(results) == len(cases), f"{len(results)} of {len(cases)} cases of {script} made"
    alone = launch([*(["-m", "fem_poroib.cli"] if script == "fem-poroib" else [script]), *cases[0]], timeout=timeout)
    first = results[0]
    assert (alone.returncode, alone.stdout, alone.stderr) == (first.returncode, first.stdout, first.stderr), (alone, first)
    return results


def errors(r):
    """Our lines on stderr (mpirun's own notice of a non-zero exit left out)."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith(("-----", "mca_"))]
    mpirun = ("Primary job", "a non-zero exit code", "mpirun detected", "the job to be terminated",
              "Process name", "Exit code", "The first process", "prterun detected",
              "/opal/mca/", "reachable pairing", "PMIX ERROR")  # Open MPI 5's own notices and transport warnings
    return [ln for ln in lines if not any(m in ln for m in mpirun)]


def snapshot(folder):
    """Every file of a folder (hidden ones too) and its bytes."""
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir()) if p.is_file()}


def finish(p, timeout=60, stdout=False):
    """Wait for the run ``p`` (started in a session of its own) and return (its status, stderr), or with
    ``stdout`` (status, stdout, stderr); kill its session if it does not end within ``timeout`` s."""
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    return (p.returncode, out, err) if stdout else (p.returncode, err)
