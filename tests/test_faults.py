"""Faults of a run: signals (serial and under mpirun), a blow-up between checks, an end time between steps.

Every process runs under a timeout, so a hang fails the test instead of stalling the suite.
"""

import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import finish, launch_each
from mpi4py import MPI

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "demos" / "radial_relaxation.py"
ENV = dict(os.environ, PYTHONUNBUFFERED="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
# Open MPI 5's mpirun (prterun) kills its ranks at once when it is signalled (measured in Debian 13: a rank's
# SIGTERM handler never runs); Open MPI 4's forwards SIGTERM and kills them one second later.
OPEN_MPI_5 = "Open MPI v5" in MPI.Get_library_version()


def start(args, nproc=1):
    """Start the radial demo (serially or under mpirun) and return once it is stepping."""
    cmd = [sys.executable, "-u", str(DEMO), *args]
    if nproc > 1:
        cmd = ["mpirun", "-n", str(nproc), *cmd]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                         start_new_session=True)
    sel = selectors.DefaultSelector()
    sel.register(p.stdout, selectors.EVENT_READ)
    deadline = time.time() + 120
    while time.time() < deadline:
        if sel.select(timeout=1.0) and "L2/qmax" in p.stdout.readline():
            time.sleep(0.5)  # well inside the stepping loop
            return p
        if p.poll() is not None:
            break
    p.kill()
    raise AssertionError("the demo never started stepping: " + p.stderr.read()[-2000:])


def rank_pids(p):
    """The pids of the ranks mpirun ``p`` started."""
    out = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True, timeout=10).stdout
    return [int(x) for x in out.split()]


def assert_checkpoint(path, signame, err):
    assert f"by {signame}; checkpoint written to {path}" in err and "Traceback" not in err, err[-2000:]
    saved = np.load(path)
    assert int(saved["steps"]) > 0 and np.all(np.isfinite(saved["q"]))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_serial_writes_a_checkpoint_and_exits_with_its_status(tmp_path, sig):
    ck = tmp_path / "c.npz"
    p = start(["--N", "32", "--t-end", "100", "--checkpoint", str(ck)])
    p.send_signal(sig)
    code, err = finish(p)
    assert code == 128 + sig, err
    assert_checkpoint(ck, signal.Signals(sig).name, err)


@pytest.mark.skipif(OPEN_MPI_5, reason="Open MPI 5's mpirun kills its ranks without a signal they can handle")
def test_sigterm_to_mpirun_stops_every_rank_with_a_checkpoint(tmp_path):
    """mpirun forwards the signal to its ranks as SIGTERM and kills them one second later: they
    agree on the step, write the checkpoint and exit before that (mpirun itself then exits 1)."""
    ck = tmp_path / "c.ckpt"
    p = start(["--N", "32", "--t-end", "100", "--checkpoint", str(ck)], nproc=2)
    t0 = time.time()
    p.send_signal(signal.SIGTERM)
    code, err = finish(p)
    assert code != 0 and time.time() - t0 < 10
    assert f"by SIGTERM; checkpoint written to {ck}" in err and "Traceback" not in err, err[-2000:]
    manifest = np.load(ck / "manifest.npz")
    assert int(manifest["ranks"]) == 2 and (ck / str(manifest["step"]) / "rank00001.npz").exists()


def test_sigterm_to_one_rank_stops_both(tmp_path):
    """A signal to one rank only (a scheduler's kill of one task) stops every rank at the same step."""
    ck = tmp_path / "c.npz"
    p = start(["--N", "32", "--t-end", "100", "--checkpoint", str(ck)], nproc=2)
    pids = rank_pids(p)
    assert len(pids) == 2
    os.kill(pids[-1], signal.SIGTERM)
    code, err = finish(p)
    assert code == 143, err[-2000:]
    assert_checkpoint(ck, "SIGTERM", err)


def test_second_signal_exits_at_once_and_keeps_the_last_checkpoint(tmp_path):
    ck = tmp_path / "c.npz"
    p = start(["--N", "64", "--t-end", "100", "--checkpoint", str(ck), "--checkpoint-every", "0.02"])
    time.sleep(1.0)
    before = np.load(ck)["steps"]
    p.send_signal(signal.SIGTERM)
    p.send_signal(signal.SIGTERM)
    code, err = finish(p)
    assert code == 143 and ("again: exiting without a checkpoint" in err or "by SIGTERM" in err), err[-2000:]
    saved = np.load(ck)  # whole: the previous checkpoint or the one of the first signal
    assert int(saved["steps"]) >= int(before) and np.all(np.isfinite(saved["q"]))
    assert not list(tmp_path.glob(".*.tmp"))  # nor a temporary of the write the second signal stopped


def test_blow_up_between_checks_is_never_reported_as_success(tmp_path):
    """The viscous bleb at 66 times its stable step, allowed to start: the run stops with exit 3 and keeps
    its last good state; the final checkpoint is not written."""
    ck = tmp_path / "bleb.npz"
    out = subprocess.run([sys.executable, "-m", "fem_poroib.cli", "run", str(ROOT / "demos" / "bleb_viscous_per_point.toml"),
                          "--set", "time.dt=1e-2", "--t-end", "0.05", "--checkpoint", str(ck), "--progress", "0",
                          "--allow-unstable-dt"],
                         capture_output=True, text=True, timeout=300, env=ENV)
    assert out.returncode == 3, out.stderr
    assert "unstable at step" in out.stderr and "Traceback" not in out.stderr
    assert not ck.exists()
    last_good = np.load(tmp_path / "bleb.last_good.npz")
    assert all(np.all(np.isfinite(last_good[k])) for k in last_good.files if last_good[k].dtype.kind == "f")


def test_end_time_between_steps_is_reached_exactly(tmp_path):
    """t-end = 0.001 with dt = 3e-4: three steps and one of 1e-4; the saved time is t-end."""
    save = tmp_path / "r.npz"
    out = subprocess.run([sys.executable, str(DEMO), "--N", "32", "--dt", "3e-4", "--t-end", "0.001", "--save",
                          str(save)], capture_output=True, text=True, timeout=300, env=ENV)
    assert out.returncode == 0, out.stderr
    saved = np.load(save)
    assert abs(float(saved["t"]) - 0.001) < 1e-15 and int(saved["steps"]) == 4


@pytest.mark.parametrize("nproc", [1, 2])
def test_end_time_before_the_first_step_takes_one_short_step(tmp_path, nproc):
    """--t-end 0.1 with the scene's time.dt = 0.125 (and progress lines on, as by default): one step of 0.1.
    The progress line had no start mark for it (a TypeError)."""
    ck = tmp_path / "c.npz"
    cmd = [sys.executable, "-m", "fem_poroib.cli", "run", str(ROOT / "demos" / "crawl_elastic.toml"), "--set",
           "time.dt=0.125", "--t-end", "0.1", "--checkpoint", str(ck)]
    out = subprocess.run(["mpirun", "-n", str(nproc), *cmd] if nproc > 1 else cmd, capture_output=True, text=True,
                         timeout=300, env=ENV)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr[-2000:]
    saved = np.load(ck)
    assert float(saved["t"]) == 0.1 and int(saved["steps"]) == 1 and float(saved["dt"]) == 0.125


# --- checkpoints: damaged, of another run, of another configuration -------------------------------
def radial(*args, nproc=1, timeout=300):
    cmd = [sys.executable, str(DEMO), "--N", "32", *args]
    if nproc > 1:
        cmd = ["mpirun", "-n", str(nproc), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=ENV)


def one_line_error(out, code, *phrases):
    lines = [l for l in out.stderr.splitlines() if "error" in l]
    assert out.returncode == code, out.stderr[-2000:]
    assert "Traceback" not in out.stderr and lines, out.stderr[-2000:]
    assert all(p in lines[0] for p in phrases), lines[0]


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A gathered and a per-rank (2 ranks) checkpoint of the radial demo at t = 0.004."""
    folder = tmp_path_factory.mktemp("ck")
    assert radial("--t-end", "0.004", "--checkpoint", str(folder / "c.npz"), "--checkpoint-every", "0.004"
                  ).returncode == 0
    assert radial("--t-end", "0.004", "--checkpoint", str(folder / "c.ckpt"), "--checkpoint-every", "0.004",
                  nproc=2).returncode == 0
    return folder


def damaged_copy(src, dst, how):
    data = bytearray(Path(src).read_bytes())
    if how == "truncated":
        data = data[: len(data) // 2]
    else:  # one bit flipped in the middle of the file
        data[len(data) // 2] ^= 0x10
    Path(dst).write_bytes(bytes(data))


@pytest.mark.parametrize("how", ["truncated", "bit-flipped"])
def test_damaged_gathered_checkpoint_is_refused_in_one_line(checkpoints, tmp_path, how):
    bad = tmp_path / "bad.npz"
    damaged_copy(checkpoints / "c.npz", bad, how)
    one_line_error(radial("--t-end", "0.008", "--restart", str(bad), "--save", str(tmp_path / "r.npz")), 2,
                   "restart:", "checkpoint")
    assert not (tmp_path / "r.npz").exists()


@pytest.mark.parametrize("how", ["truncated", "bit-flipped"])
def test_damaged_rank_file_fails_on_every_rank_without_a_hang(checkpoints, tmp_path, how):
    """One rank's file of a .ckpt damaged: the checksum in the manifest refuses it, on both ranks, at once."""
    import shutil

    ck = tmp_path / "c.ckpt"
    shutil.copytree(checkpoints / "c.ckpt", ck)
    step = str(np.load(ck / "manifest.npz")["step"])
    damaged_copy(checkpoints / "c.ckpt" / step / "rank00001.npz", ck / step / "rank00001.npz", how)
    t0 = time.time()
    out = radial("--t-end", "0.008", "--restart", str(ck), nproc=2, timeout=120)
    one_line_error(out, 2, "restart:", "checksum")
    assert time.time() - t0 < 60
    serial = radial("--t-end", "0.008", "--restart", str(ck), timeout=120)  # rank 0 assembles: the same refusal
    one_line_error(serial, 2, "restart:", "checksum")


@pytest.mark.parametrize("nproc", [1, 2])
def test_restart_from_a_manifest_or_with_a_slash_takes_the_ckpt_folder(checkpoints, tmp_path, nproc):
    """--restart DIR.ckpt/manifest.npz read the manifest as a gathered checkpoint and blamed a curve's shape."""
    ends = {}
    for name, given in [("folder", checkpoints / "c.ckpt"), ("manifest", checkpoints / "c.ckpt" / "manifest.npz"),
                        ("slash", f"{checkpoints / 'c.ckpt'}/")]:
        out = radial("--t-end", "0.008", "--restart", str(given), "--save", str(tmp_path / f"{name}.npz"),
                     nproc=nproc, timeout=120)
        assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr[-2000:]
        ends[name] = np.load(tmp_path / f"{name}.npz")
    assert float(ends["folder"]["t"]) == 0.008
    for name in ("manifest", "slash"):
        assert all(np.array_equal(ends[name][k], ends["folder"][k]) for k in ("q", "s", "t", "steps")), name


def test_restart_from_a_rank_file_or_a_lone_manifest_says_to_pass_the_folder(checkpoints, tmp_path):
    ck = checkpoints / "c.ckpt"
    rank_file = ck / str(np.load(ck / "manifest.npz")["step"]) / "rank00000.npz"
    one_line_error(radial("--t-end", "0.008", "--restart", str(rank_file)), 2,
                   f"restart: a rank file of a per-rank checkpoint: pass its .ckpt folder, {ck}")
    lone = tmp_path / "manifest.npz"
    lone.write_bytes((ck / "manifest.npz").read_bytes())
    one_line_error(radial("--t-end", "0.008", "--restart", str(lone)), 2,
                   "restart: the manifest of a per-rank checkpoint, out of its .ckpt folder: pass the .ckpt folder")


def test_checkpoint_of_another_configuration_names_what_differs(checkpoints, tmp_path):
    out = radial("--t-end", "0.008", "--restart", str(checkpoints / "c.npz"), "--kernel", "peskin3")
    one_line_error(out, 2, "restart: fluid:", "kernel peskin4", "kernel peskin3", "--force")
    out = radial("--t-end", "0.008", "--restart", str(checkpoints / "c.npz"), "--mu-E", "0.06")
    one_line_error(out, 2, "restart: HyperelasticForce on network: mu_E: the checkpoint has 0.05, this run 0.06")
    forced = radial("--t-end", "0.008", "--restart", str(checkpoints / "c.npz"), "--mu-E", "0.06", "--force")
    assert forced.returncode == 0 and "warning: restarting despite a difference: HyperelasticForce" in forced.stdout


def test_checkpoint_of_another_scene_is_refused(tmp_path):
    """The viscous bleb restarted from a poroelastic bleb's checkpoint: refused, naming the first difference."""
    ck = tmp_path / "poro.npz"
    scenes = ROOT / "demos"
    run = [sys.executable, "-m", "fem_poroib.cli", "run", "--progress", "0"]
    assert subprocess.run(run + [str(scenes / "bleb_poroelastic_literal.toml"), "--t-end", "0.002", "--checkpoint", str(ck)],
                          capture_output=True, text=True, timeout=300, env=ENV).returncode == 0
    out = subprocess.run(run + [str(scenes / "bleb_viscous_literal.toml"), "--t-end", "0.004", "--restart", str(ck),
                                "--checkpoint", str(tmp_path / "v.npz")],
                         capture_output=True, text=True, timeout=300, env=ENV)
    one_line_error(out, 2, "restart:")
    assert not (tmp_path / "v.npz").exists()


@pytest.mark.parametrize("fault", ["nan", "missing key", "no format"])
def test_checkpoint_with_bad_content_is_refused(checkpoints, tmp_path, fault):
    data = dict(np.load(checkpoints / "c.npz"))
    if fault == "nan":
        data["q"] = data["q"].copy()
        data["q"][3, 1] = np.nan
    elif fault == "missing key":
        del data["dt"]
    else:
        del data["format"], data["fingerprint"]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    phrase = {"nan": "NaN/Inf in q", "missing key": "no dt", "no format": "format 1"}[fault]
    one_line_error(radial("--t-end", "0.008", "--restart", str(bad)), 2, "restart:", phrase)


BAD_SCALARS = {  # entry: (value, what the line says)
    "no fingerprint": (None, "not a checkpoint of this program, or of an older format (format 2 but no fingerprint "
                             "entry)"),
    "dt": (-1.0, "the checkpoint's dt = -1.0 must be finite and > 0"),
    "dt zero": (0.0, "the checkpoint's dt = 0.0 must be finite and > 0"),
    "dt nan": (np.nan, "the checkpoint's dt = nan must be finite and > 0"),
    "t0": (-0.5, "the checkpoint's t0 = -0.5 must be finite and >= 0"),
    "t": (np.inf, "the checkpoint's t = inf must be finite and >= 0"),
    "steps": (-3, "the checkpoint's steps = -3 must be a whole number >= 0"),
    "steps half": (2.5, "the checkpoint's steps = 2.5 must be a whole number >= 0"),
    "steps0": (10**6, "the checkpoint's steps0 = 1000000 must be <= steps = "),
    "dt array": (np.array([1e-3, 2e-3]), "the checkpoint's dt = an array of shape (2,) must be one number"),
}


def _with_scalar(data, fault):
    value, _ = BAD_SCALARS[fault]
    if value is None:
        del data["fingerprint"]
    else:
        data[fault.split()[0]] = np.asarray(value)
    return data


def test_checkpoint_with_impossible_scalars_is_refused(checkpoints, tmp_path):
    """A checkpoint holding dt = -1 printed 'dt = -1, -625 steps' and spun at full CPU; one without its
    fingerprint raised a KeyError.  Each is refused in one line naming the entry and its value (the ten
    restarts in one process; one spinning would stop it at the timeout)."""
    cases = []
    for i, fault in enumerate(BAD_SCALARS):
        bad = tmp_path / f"bad_{i}.npz"
        np.savez(bad, **_with_scalar(dict(np.load(checkpoints / "c.npz")), fault))
        cases.append(["--N", "32", "--t-end", "0.008", "--restart", str(bad)])
    for fault, args, r in zip(BAD_SCALARS, cases, launch_each(DEMO, cases, timeout=180)):
        one_line_error(r, 2, "restart:", BAD_SCALARS[fault][1], args[-1])


@pytest.mark.parametrize("fault", ["no fingerprint", "dt", "steps half"])
def test_per_rank_manifest_with_impossible_scalars_is_refused_on_every_rank(checkpoints, tmp_path, fault):
    import shutil

    ck = tmp_path / "c.ckpt"
    shutil.copytree(checkpoints / "c.ckpt", ck)
    np.savez(ck / "manifest.npz", **_with_scalar(dict(np.load(ck / "manifest.npz")), fault))
    one_line_error(radial("--t-end", "0.008", "--restart", str(ck), nproc=2, timeout=120), 2, "restart:",
                   BAD_SCALARS[fault][1])


def test_checkpoint_scalars_that_mean_none_are_not_refused(checkpoints, tmp_path):
    """What a run writes before its first estimate or accepted step (ρ NaN, the smallest Δt +Inf) restarts;
    the check for NaN in the structures' arrays refused them in a gathered checkpoint."""
    data = dict(np.load(checkpoints / "c.npz"))
    data.update(adaptive_rho=np.nan, adaptive_dt_min=np.inf, integrator__forcing_rho=np.nan)
    ok = tmp_path / "none.npz"
    np.savez(ok, **data)
    out = radial("--t-end", "0.008", "--restart", str(ok))
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr[-2000:]


def test_failure_on_one_rank_aborts_the_job_instead_of_hanging(tmp_path):
    """A ParameterError on rank 1 only while rank 0 waits in a collective: within a few seconds rank 1
    says what went wrong and aborts the job (MPI_Abort), instead of both spinning forever."""
    script = tmp_path / "one_rank.py"
    script.write_text(
        "from mpi4py import MPI\n"
        "from fem_poroib.cli import run_main\n"
        "from fem_poroib.errors import ParameterError\n"
        "def main(argv):\n"
        "    if MPI.COMM_WORLD.rank == 1:\n"
        "        raise ParameterError('mesh', 'unreadable on this rank')\n"
        "    MPI.COMM_WORLD.barrier()\n"
        "run_main(main)\n")
    t0 = time.time()
    out = subprocess.run(["mpirun", "-n", "2", sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, env=ENV)
    assert out.returncode != 0 and time.time() - t0 < 60
    assert "error on rank 1 only, aborting the job: one_rank.py: error: mesh: unreadable on this rank" in out.stderr


def test_mesh_of_another_disk_is_refused(tmp_path):
    """The reference describes the R = 0.3 disk only: a mesh of another one is refused, not measured."""
    mesh = tmp_path / "small.xdmf"
    made = subprocess.run([sys.executable, "-m", "fem_poroib.cli", "mesh", "disk", "--R", "0.2", "--h", "0.05",
                           "--output", str(mesh)], capture_output=True, text=True, timeout=120, env=ENV)
    assert made.returncode == 0, made.stderr
    one_line_error(radial("--t-end", "0.002", "--mesh", str(mesh)), 2, "mesh:", "radius 0.3")


@pytest.fixture(scope="module")
def repeated_triangle(tmp_path_factory):
    """The radial disk meshed by gmsh with one triangle listed a second time, its vertices in another order."""
    import meshio

    folder = tmp_path_factory.mktemp("mesh")
    made = subprocess.run([sys.executable, "-m", "fem_poroib.cli", "mesh", "disk", "--h", "0.05", "--output",
                           str(folder / "disk.xdmf")], capture_output=True, text=True, timeout=120, env=ENV)
    assert made.returncode == 0, made.stderr
    disk = meshio.read(folder / "disk.xdmf")
    cells = disk.cells_dict["triangle"]
    meshio.write(folder / "repeated.vtu", meshio.Mesh(disk.points, [("triangle", np.vstack([cells, cells[5, ::-1]]))]))
    return folder / "repeated.vtu", len(cells)


@pytest.mark.parametrize("nproc", [1, 2])
def test_mesh_with_a_repeated_triangle_is_refused_before_dolfinx(repeated_triangle, nproc):
    """dolfinx's mesh creation corrupted its heap on it (exit 134; under mpirun a TypeError)."""
    mesh, n = repeated_triangle
    out = radial("--t-end", "0.002", "--mesh", str(mesh), nproc=nproc, timeout=120)
    one_line_error(out, 2, f"mesh: cell {n} repeats cell 5 (vertices ", "each triangle must be listed once", str(mesh))


SECOND_SIGNAL_WHILE_WRITING = """
import os, signal, sys
from pathlib import Path
from mpi4py import MPI
from fem_poroib.io import files
from fem_poroib.stepping.interrupts import Interrupts

path = Path(sys.argv[1]) / f"rank{MPI.COMM_WORLD.rank}.npz"
files.save_bytes_atomic(path, b"the previous checkpoint")
MPI.COMM_WORLD.Barrier()  # every rank's previous checkpoint is written before any rank is signalled

def write(fh):
    fh.write(bytes(738_000))  # the checkpoint half written, when
    os.kill(os.getpid(), signal.SIGTERM)  # the first signal (its checkpoint is this write)
    os.kill(os.getpid(), signal.SIGTERM)  # and a second one arrive: the handler exits at once
    fh.write(b"never")

with Interrupts(MPI.COMM_WORLD).catching():
    files._atomic_write(path, write)
print("the write was not interrupted")
"""


@pytest.mark.parametrize("nproc", [1, 2])
def test_second_signal_during_a_write_leaves_no_temporary(tmp_path, nproc):
    """A second signal exits with os._exit, which skips the writer's clean-up: a 738 kB hidden temporary
    was left beside the checkpoint.  The handler removes the temporaries of the writes under way."""
    script = tmp_path / "second.py"
    script.write_text(SECOND_SIGNAL_WHILE_WRITING)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    cmd = [sys.executable, str(script), str(out_dir)]
    out = subprocess.run(["mpirun", "-n", str(nproc), *cmd] if nproc > 1 else cmd, capture_output=True, text=True,
                         timeout=120, env=ENV)
    assert out.returncode != 0 and "signal 15 again: exiting without a checkpoint" in out.stderr, out.stderr[-2000:]
    assert "not interrupted" not in out.stdout and (nproc > 1 or out.returncode == 143)
    assert sorted(p.name for p in out_dir.iterdir()) == [f"rank{r}.npz" for r in range(nproc)]
    assert all((out_dir / f"rank{r}.npz").read_bytes() == b"the previous checkpoint" for r in range(nproc))
