"""The radial relaxation demo (paper Sec. 3): accuracy, MPI parity, command-line behaviour."""

import os
import selectors
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import launch, launch_each

from fem_poroib import radial
from fem_poroib.reference import RadialExact

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "demos" / "radial_relaxation.py"


def run(args, nproc=1, timeout=600):
    return launch([DEMO, *args], nproc, timeout)


def test_coarse_run_meets_error_bound():
    """N = 32 to t = 0.1 against the exact series: errors measured 4.3e-4 (L2), 1.1e-3 (L∞)."""
    sim, problem = radial.setup(N=32)
    sim.advance_to(0.1)
    l2, linf = radial.errors(sim, problem, RadialExact(problem), sim.t)
    assert l2 < 6e-4 and linf < 1.5e-3


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="needs mpirun")
def test_serial_and_parallel_runs_agree(tmp_path):
    out1, out2 = tmp_path / "n1.npz", tmp_path / "n2.npz"
    args = ["--N", "32", "--t-end", "0.02"]
    r1 = run([*args, "--save", str(out1)])
    r2 = run([*args, "--save", str(out2)], nproc=2)
    assert r1.returncode == 0, r1.stderr
    assert r2.returncode == 0, r2.stderr
    a, b = np.load(out1), np.load(out2)
    for key in ("s", "q", "dA", "t", "center", "steps", "wall_s"):
        assert key in a.files
    assert int(b["ranks"]) == 2 and a["q"].shape == b["q"].shape
    assert np.array_equal(a["s"], b["s"])  # every node once, in the same order
    assert np.abs(a["q"] - b["q"]).max() <= 1e-10 * np.abs(a["q"]).max()
    # only rank 0 prints: the table appears once
    assert r2.stdout.count("L2/qmax") == 1


BAD = [
    (["--N", "7"], "N"),
    (["--N", "8"], "N"),
    (["--dt", "-1"], "dt"),
    (["--t-end", "0"], "t-end"),
    (["--kernel", "gauss"], "--kernel"),
    (["--model", "rubber"], "--model"),
    (["--save", "out.txt"], "save"),
    (["--mu", "0"], "mu"),
    (["--xi", "-1"], "xi"),
    (["--mu-E", "0"], "mu_E"),
    (["--lambda-E", "-0.1"], "lambda_E"),
    (["--mesh", "no/such/file.msh"], "mesh"),
    (["--mesh", "README.md"], "mesh"),
    (["--mesh", "meshes/ball.geo"], "mesh"),
    (["--t-end", "inf"], "t-end"),
    (["--t-end", "nan"], "t-end"),
    (["--dt", "nan"], "dt"),
    (["--dt", "1e-300"], "dt"),
    (["--dt", "0.5", "--t-end", "0.1"], "dt"),
    (["--mu", "inf"], "mu"),
    (["--xi", "1e-300"], "dt"),
    (["--N", "100000"], "N"),
    (["--save", "/proc/no/r.npz"], "save"),
    (["--output", "/proc/no"], "output"),
    (["--dim", "3", "--N", "256"], "N"),
    (["--dim", "3", "--model", "spring"], "dim"),
    (["--dim", "4"], "--dim"),
    (["--integrator", "rk4"], "--integrator"),
    (["--integrator", "sdirk2"], "dt"),
    (["--integrator", "rkc2"], "dt"),
    (["--adapt-every", "-1"], "adapt-every"),
    (["--dt", "abc"], "dt"),
    (["--grid", "slabs"], "--grid"),
    (["--checkpoint", "run.h5"], "checkpoint"),
]


def test_bad_input():
    """Each bad input is refused in one line naming it, exit 2, no traceback (the cases in one process).
    A step too large for the forces is found with the forces built, whose kernels compile on a machine's
    first run and say so on a line of their own, once (not an error line: left out here, so that the
    test does not depend on whether an earlier test compiled them)."""
    for (args, name), r in zip(BAD, launch_each(DEMO, [args for args, _ in BAD])):
        assert r.returncode == 2, (args, r.stderr)
        lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("compiling ")]
        assert len(lines) == 1 and name in lines[0] and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="needs mpirun")
@pytest.mark.parametrize("args, name", [(["--mesh", "no/such/file.geo"], "mesh"), (["--output", "/proc/no"], "output"),
                                        (["--mesh", "meshes/ball.geo"], "mesh")])
def test_bad_input_under_mpi_does_not_hang(args, name):
    """An error found on rank 0 alone (gmsh, a file) reaches every rank: one line, exit 2, no hang."""
    r = run(["--N", "16", *args], nproc=2, timeout=120)
    assert r.returncode == 2
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and name in errors[0] and "Traceback" not in r.stderr


def test_unstable_run_exit_code(tmp_path):
    save = tmp_path / "r.npz"
    r = run(["--N", "32", "--dt", "0.05", "--t-end", "1", "--save", str(save), "--allow-unstable-dt"])
    assert r.returncode == 3, r.stderr
    assert "unstable at step" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "r.checkpoint.last_good.npz").exists() and not save.exists()  # beside the checkpoint


@pytest.mark.parametrize("nproc", [1, 2])
def test_restart_continues_identically(tmp_path, nproc):
    """--checkpoint-every, then --restart from the middle: the same final displacement as one run."""
    if nproc > 1 and shutil.which("mpirun") is None:
        pytest.skip("needs mpirun")
    whole, part = tmp_path / "whole.npz", tmp_path / "part.npz"
    ck = tmp_path / "ck.npz"
    args = ["--N", "32", "--dt", "5e-4"]
    assert run([*args, "--t-end", "0.03", "--save", str(whole)], nproc).returncode == 0
    r = run([*args, "--t-end", "0.02", "--checkpoint", str(ck), "--checkpoint-every", "0.01"], nproc)
    assert r.returncode == 0, r.stderr
    r = run([*args, "--t-end", "0.03", "--restart", str(ck), "--save", str(part)], nproc)
    assert r.returncode == 0, r.stderr
    assert "restarted from" in r.stdout
    a, b = np.load(whole), np.load(part)
    assert int(b["steps"]) == int(a["steps"]) == 60
    assert np.array_equal(a["q"], b["q"])  # bit for bit, also in parallel (one Scotch thread: the same partition)


def test_sigint_writes_checkpoint_and_exits_cleanly(tmp_path):
    ck = tmp_path / "ck.npz"
    cmd = [sys.executable, str(DEMO), "--N", "64", "--dt", "1e-5", "--t-end", "10", "--checkpoint", str(ck)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"))
    try:
        sel = selectors.DefaultSelector()
        sel.register(p.stdout, selectors.EVENT_READ)
        deadline, started = time.time() + 120, False
        while time.time() < deadline and not started:  # wait until it is stepping (the header is printed)
            if sel.select(timeout=1.0):
                line = p.stdout.readline()
                started = "L2/qmax" in line
        assert started, "the demo never printed its table header"
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "interrupted at step" in err and "Traceback" not in err
    saved = np.load(ck)
    assert int(saved["steps"]) > 0 and np.all(np.isfinite(saved["q"]))


def test_sigkill_leaves_the_last_checkpoint_readable(tmp_path):
    """Killed with SIGKILL while checkpointing often: the checkpoint file is whole, no temporary is left as it."""
    ck = tmp_path / "ck.npz"
    cmd = [sys.executable, str(DEMO), "--N", "32", "--dt", "1e-5", "--t-end", "100", "--checkpoint", str(ck),
           "--checkpoint-every", "1e-4"]  # a checkpoint every 10 steps
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not ck.exists():
            time.sleep(0.2)
        assert ck.exists(), "no checkpoint was written"
        time.sleep(1.5)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    with np.load(ck) as saved:
        steps = int(saved["steps"])
        assert steps > 0 and steps % 10 == 0 and np.all(np.isfinite(saved["q"]))
    assert sorted(f.name for f in tmp_path.iterdir() if not f.name.startswith(".")) == ["ck.npz"]


@pytest.mark.parametrize("nproc", [1, 2])
def test_three_d_run_saves_the_same_keys(tmp_path, nproc):
    """--dim 3: the ball in the unit cube, the 2-D --save keys with 3 columns, serial = parallel."""
    saves = {}
    for n in sorted({1, nproc}):
        saves[n] = tmp_path / f"b{n}.npz"
        r = run(["--dim", "3", "--N", "16", "--t-end", "0.02", "--save", str(saves[n])], nproc=n)
        assert r.returncode == 0, r.stderr
    a = np.load(saves[1])
    two_d = {"s", "q", "dA", "t", "center", "steps", "wall_s", "dt", "N", "model", "kernel", "ranks", "times", "L2",
             "Linf", "reference"}
    assert two_d <= set(a.files) and a["s"].shape[1] == a["q"].shape[1] == 3 and len(a["center"]) == 3
    assert a["L2"][-1] < 3e-2  # measured 2.1e-2 at t = 0.02 (9.1e-3 at 0.05)
    if nproc == 2:
        b = np.load(saves[2])
        assert np.abs(a["q"] - b["q"]).max() <= 1e-10 * np.abs(a["q"]).max()


@pytest.mark.parametrize("integrator, dt, tolerance", [("explicit-euler", "1e-3", 0.0), ("sdirk2", "0.005", 1e-9)])
def test_three_d_restart_continues(tmp_path, integrator, dt, tolerance):
    """3-D checkpoint + restart: bit for bit with forward Euler; to Newton's tolerance with SDIRK2 (the
    restarted run factorises its Jacobian at the restart state, the straight run kept an older one)."""
    whole, part, ck = tmp_path / "w.npz", tmp_path / "p.npz", tmp_path / "ck.npz"
    args = ["--dim", "3", "--N", "16", "--integrator", integrator, "--dt", dt]
    assert run([*args, "--t-end", "0.03", "--save", str(whole)]).returncode == 0
    assert run([*args, "--t-end", "0.02", "--checkpoint", str(ck), "--checkpoint-every", "0.01"]).returncode == 0
    r = run([*args, "--t-end", "0.03", "--restart", str(ck), "--save", str(part)])
    assert r.returncode == 0 and "restarted from" in r.stdout, r.stderr
    a, b = np.load(whole), np.load(part)
    assert int(a["steps"]) == int(b["steps"])
    assert np.abs(a["q"] - b["q"]).max() <= tolerance * np.abs(a["q"]).max()  # measured 0 and 1.6e-11
