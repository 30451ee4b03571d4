"""The distributed grid (mpi4py-fft; x-slabs, and x–y pencils in 3-D) gives the replicated grid's results: solver,
transfer, whole runs, output, restart."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import launch

from fem_poroib.cli import load_script
from fem_poroib.fluid import choose_layout
from fem_poroib.fluid.distributed import available
from fem_poroib.io import checkpoint
from fem_poroib.io.paraview import read_vti

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.skipif(not available(), reason="needs mpi4py-fft (python3-mpi4py-fft)")


@pytest.mark.parametrize("nproc", [1, 2, 4])
def test_distributed_matches_replicated(nproc):
    """Slabs and pencils; on 4 ranks the pencils are a 2 x 2 grid of ranks (the check asserts it)."""
    if nproc > 1 and shutil.which("mpirun") is None:
        pytest.skip("needs mpirun")
    r = launch([ROOT / "tests" / "distributed_check.py"], nproc=nproc, timeout=300, oversubscribe=nproc > 2)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "worst relative difference stokes" in r.stdout


def needs_mpirun():
    if shutil.which("mpirun") is None:
        pytest.skip("needs mpirun")


RADIAL = ROOT / "demos" / "radial_relaxation.py"


@pytest.mark.parametrize("dim, N, t_end, layout, nproc", [(2, 32, "0.005", "distributed", 2),
                                                         (3, 16, "0.02", "distributed", 2),
                                                         (3, 16, "0.02", "pencils", 4)])
def test_distributed_run_matches_the_serial_replicated_run(tmp_path, dim, N, t_end, layout, nproc):
    """The whole immersed system on slabs under mpirun -n 2 (pencils: -n 4, a 2 x 2 grid of ranks) = the serial
    replicated run to 1e-10, fluid output too."""
    needs_mpirun()
    args = ["--dim", str(dim), "--N", str(N), "--t-end", t_end]
    serial = launch([RADIAL, *args, "--save", str(tmp_path / "a.npz"), "--output", str(tmp_path / "a")])
    assert serial.returncode == 0, serial.stderr
    slabs = launch([RADIAL, *args, "--grid", layout, "--save", str(tmp_path / "b.npz"),
                    "--output", str(tmp_path / "b")], nproc=nproc, oversubscribe=nproc > 2)
    assert slabs.returncode == 0, slabs.stderr
    assert f"{layout} grid, {nproc} rank(s)" in slabs.stdout
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert int(a["steps"]) == int(b["steps"]) > 5
    assert np.abs(a["q"] - b["q"]).max() <= 1e-10 * np.abs(a["q"]).max()  # measured 6e-14 (3-D)
    last = sorted((tmp_path / "b").glob("fluid_*.pvti"))[-1]
    assert len(list((tmp_path / "b").glob(last.stem + "_p*.vti"))) == nproc  # one piece per rank
    whole, pieces = read_vti(tmp_path / "a" / (last.stem + ".vti")), read_vti(last)
    for name in ("velocity", "pressure"):
        assert pieces[name].shape == whole[name].shape
        assert np.abs(pieces[name] - whole[name]).max() <= 1e-10 * np.abs(whole[name]).max()


def test_distributed_restart_continues_bit_for_bit(tmp_path):
    """A 2-rank run on slabs, stopped at a checkpoint and restarted, ends exactly where the straight run does."""
    needs_mpirun()
    args = ["--dim", "3", "--N", "16", "--dt", "1e-3", "--grid", "distributed"]
    whole, part, ck = tmp_path / "w.npz", tmp_path / "p.npz", tmp_path / "ck.npz"
    assert launch([RADIAL, *args, "--t-end", "0.03", "--save", str(whole)], nproc=2).returncode == 0
    assert launch([RADIAL, *args, "--t-end", "0.02", "--checkpoint", str(ck), "--checkpoint-every", "0.01"],
                  nproc=2).returncode == 0
    r = launch([RADIAL, *args, "--t-end", "0.03", "--restart", str(ck), "--save", str(part)], nproc=2)
    assert r.returncode == 0 and "restarted from" in r.stdout, r.stderr
    a, b = np.load(whole), np.load(part)
    assert int(a["steps"]) == int(b["steps"]) == 30 and np.array_equal(a["q"], b["q"])


def test_ball_in_flow_on_slabs_matches_the_replicated_grid(tmp_path):
    """The body force of the shear flow lives on each rank's slab: same ball as the serial replicated run."""
    needs_mpirun()
    args = [ROOT / "demos" / "ball_in_flow.py", "--N", "16", "--t-end", "0.06", "--progress", "0", "--out", str(tmp_path)]
    runs = {}
    for grid, n in (("replicated", 1), ("distributed", 2)):
        path = tmp_path / f"{grid}.json"
        r = launch([*args, "--grid", grid, "--json", str(path)], nproc=n)
        assert r.returncode == 0, r.stderr
        runs[grid] = json.loads(path.read_text())
    for key in ("volume_ratio_end", "angular_velocity_z_end", "mean_relative_speed"):
        a, b = runs["replicated"][key], runs["distributed"][key]
        assert abs(a - b) <= 1e-10 * abs(a), (key, a, b)


def test_slabs_thinner_than_the_ghost_layer_are_refused():
    needs_mpirun()
    r = launch([RADIAL, "--dim", "3", "--N", "16", "--grid", "distributed", "--t-end", "0.001"], nproc=6,
               oversubscribe=True)  # 16 planes on 6 ranks: two slabs of 2
    assert r.returncode == 2 and "N: every rank's block must be at least 3 planes thick" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    r = launch([RADIAL, "--dim", "3", "--N", "16", "--grid", "pencils", "--t-end", "0.001"], nproc=6,
               oversubscribe=True)  # pencils go past the slabs' limit: a 3 x 2 grid of ranks, blocks of 5 or 6 by 8
    assert r.returncode == 0 and "pencils grid, 6 rank(s)" in r.stdout, r.stderr[-3000:]


def test_benchmark_checks_the_exact_solution(tmp_path):
    path = tmp_path / "d.json"
    r = launch([ROOT / "benchmarks" / "distributed_stokes.py", "--dim", "3", "--N", "16", "--repeats", "1",
                "--json", str(path)], nproc=2, timeout=300)
    assert r.returncode == 0, r.stderr
    row = json.loads(path.read_text())
    assert row["max_error"] < 1e-12 and row["ranks"] == 2 and [tuple(s) for s in row["local_shapes"]] == [(8, 16, 16)] * 2


def test_scaling_benchmark_quick(tmp_path):
    """benchmarks/scaling.py --quick: both layouts on 1 and 2 ranks, phases and memory per rank, same state."""
    needs_mpirun()
    r = launch([ROOT / "benchmarks" / "scaling.py", "--quick", "--out", str(tmp_path)], timeout=600)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "scaling_strong_N16.json").read_text())["rows"]
    assert [(x["grid"], x["ranks"]) for x in rows] == [("replicated", 1), ("distributed", 1), ("replicated", 2),
                                                        ("distributed", 2)]
    for x in rows:
        assert x["state"] == "ok" and len(x["per_rank"]) == x["ranks"]
        assert all(p["peak_since_grid_mb"] >= p["before_grid_mb"] > 0 for p in x["per_rank"])
        assert abs(x["max_displacement"] - rows[0]["max_displacement"]) <= 1e-10 * rows[0]["max_displacement"]
    two = rows[3]
    assert [p["x_planes"] for p in two["per_rank"]] == [8, 8] and two["median_s"]["exchange"] > 0
    assert rows[2]["median_s"]["exchange"] == 0
    assert (tmp_path / "scaling_strong_N16.png").stat().st_size > 0


def processes_with(text):
    """Process ids whose command line contains ``text`` (from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as fh:
                    if text.encode() in fh.read():
                        found.append(int(entry))
            except OSError:
                pass
    return found


def test_killed_parallel_run_keeps_its_last_per_rank_checkpoint(tmp_path):
    """mpirun -n 2 on slabs, a per-rank checkpoint every 5 steps, SIGKILL to every process at some moment:
    the manifest names a complete step folder, and a restart from it reaches the straight run's state."""
    needs_mpirun()
    ck = tmp_path / "run.ckpt"
    args = ["--dim", "3", "--N", "16", "--dt", "1e-4", "--grid", "distributed"]
    cmd = ["mpirun", "-n", "2", sys.executable, str(RADIAL), *args, "--t-end", "10", "--checkpoint", str(ck),
           "--checkpoint-every", "5e-4"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (ck / "manifest.npz").exists():
            time.sleep(0.2)
        assert (ck / "manifest.npz").exists(), "no checkpoint was written"
        time.sleep(2.0)
        for pid in processes_with(str(ck)):  # both ranks and mpirun at once (the ranks are not in mpirun's group)
            os.kill(pid, signal.SIGKILL)
        p.wait(timeout=60)
        deadline = time.time() + 30
        while processes_with(str(ck)) and time.time() < deadline:
            time.sleep(0.1)
        assert not processes_with(str(ck)), "a rank survived SIGKILL"
    finally:
        if p.poll() is None:
            p.kill()
    with np.load(ck / "manifest.npz") as m:
        steps, step = int(m["steps"]), str(m["step"])
    assert steps > 0 and steps % 5 == 0
    assert sorted(f.name for f in (ck / step).iterdir()) == ["rank00000.npz", "rank00001.npz"]
    t = steps * 1e-4 + 1e-3
    straight, rest = tmp_path / "s.npz", tmp_path / "r.npz"
    assert launch([RADIAL, *args, "--t-end", repr(t), "--save", str(straight)], nproc=2).returncode == 0
    r = launch([RADIAL, *args, "--t-end", repr(t), "--restart", str(ck), "--save", str(rest),
                "--checkpoint", str(tmp_path / "other.ckpt")], nproc=2)
    assert r.returncode == 0 and f"at step {steps}" in r.stdout, r.stderr
    a, b = np.load(straight), np.load(rest)
    assert int(a["steps"]) == int(b["steps"]) and np.array_equal(a["q"], b["q"])


def test_per_rank_checkpoint_interrupted_before_its_manifest_keeps_the_previous_one(tmp_path, monkeypatch):
    """A crash after the rank files of a new checkpoint but before its manifest: restart finds the previous one."""
    demo = load_script(RADIAL)
    sim, _ = demo.setup(N=16, dt=1e-3, problem=demo.RadialProblem(dim=3))
    ck = tmp_path / "run.ckpt"
    sim.advance(3)
    sim.checkpoint(ck)
    q3 = sim.system.network.q_owned.copy()
    sim.advance(2)
    real = checkpoint.save_npz_atomic

    def crash_at_manifest(path, **arrays):
        if Path(path).name == checkpoint.MANIFEST:
            raise KeyboardInterrupt("killed")
        return real(path, **arrays)

    monkeypatch.setattr(checkpoint, "save_npz_atomic", crash_at_manifest)
    with pytest.raises(KeyboardInterrupt):
        sim.checkpoint(ck)
    monkeypatch.undo()
    assert (ck / "step000000000005").is_dir()  # the new rank file is there, but nothing names it
    fresh, _ = demo.setup(N=16, dt=1e-3, problem=demo.RadialProblem(dim=3))
    fresh.restore(ck)
    assert fresh.step_count == 3 and np.array_equal(fresh.system.network.q_owned, q3)
    fresh.checkpoint(ck)  # the next checkpoint removes the orphaned step folder
    assert sorted(p.name for p in ck.iterdir()) == ["manifest.npz", "step000000000003"]


def test_auto_layout_takes_the_distributed_grid_only_where_it_was_measured_faster():
    two, eight = SimpleNamespace(size=2), SimpleNamespace(size=8)
    assert choose_layout("auto", 256, 3, two) == "distributed"  # 1192 against 1498 ms per step (scaling.py)
    assert choose_layout("auto", 162, 3, two) == "distributed"
    assert choose_layout("auto", 128, 3, two) == "replicated"   # a tie at 128³, and one rank:
    assert choose_layout("auto", 256, 3, None) == "replicated"
    assert choose_layout("auto", 4096, 2, two) == "replicated"  # 2-D: not measured
    assert choose_layout("auto", 256, 3, two, fft="scipy") == "replicated"
    assert choose_layout("auto", 16, 3, eight) == "replicated"
    assert choose_layout("distributed", 16, 3, None) == "distributed"
