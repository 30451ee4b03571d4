"""The blebbing cell (Sec. 4.1) in short runs: the bleb starts where the links were cut."""

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import launch

from fem_poroib.cli import load_script
from fem_poroib.io.paraview import read_vti, read_vtp
from fem_poroib.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent


def run(args, nproc=1):
    r = launch([ROOT / "demos" / "bleb.py", *args], nproc)
    assert r.returncode == 0, r.stderr
    return r


def test_viscous_bleb_short(tmp_path):
    path = tmp_path / "v.json"
    run(["--model", "viscous", "--t-end", "0.2", "--sample", "0.02", "--out", str(tmp_path), "--json", str(path)])
    s = json.loads(path.read_text())
    # the pressure jump is the Laplace pressure of the two tensions, (40 + 250) / 10 pN/µm²
    assert abs(s["pressure_jump_initial"] / 29.0 - 1) < 0.05
    # the front (at the cut) loses pressure against the rear, and the membrane bulges there
    assert s["pressure_drop_peak"] < 0 and s["bleb_height_um"] > 0.2
    assert abs(s["area_change_percent"]) < 0.05  # the IB membrane keeps its area
    for key in ("pressure_jump_final", "pressure_jump_drop_percent", "peak_delay_s", "dt", "steps", "wall_s"):
        assert key in s
    assert (tmp_path / "bleb_viscous.png").stat().st_size > 0


@pytest.mark.parametrize("nproc", [1, 2])
def test_poroelastic_bleb_runs_and_writes_paraview_files(tmp_path, nproc):
    path, pv = tmp_path / "p.json", tmp_path / "pv"
    run(["--model", "poroelastic", "--t-end", "0.01", "--dt", "4e-5", "--sample", "0.005", "--out", str(tmp_path),
         "--json", str(path), "--output", str(pv), "--output-every", "0.005"], nproc)
    s = json.loads(path.read_text())
    assert s["steps"] == 250 and s["ranks"] == nproc
    assert abs(s["pressure_jump_initial"] / 29.0 - 1) < 0.1 and s["pressure_drop_peak"] < 0
    names = sorted(p.name for p in pv.iterdir())
    for stem in ("fluid", "membrane", "cortex"):
        assert f"{stem}.pvd" in names and f"{stem}_0002.{'vti' if stem == 'fluid' else 'vtp'}" in names
    assert "cytoskeleton.xdmf" in names and "cytoskeleton.h5" in names and not any(n.startswith(".") for n in names)
    pts, stretch, _ = read_vtp(pv / "membrane_0002.vtp")
    assert pts.shape == (267, 3) and np.all(np.isfinite(stretch))
    with h5py.File(pv / "cytoskeleton.h5") as f:
        assert len(f["Function/displacement"]) == 3
    assert np.all(np.isfinite(read_vti(pv / "fluid_0002.vti")["pressure"]))


def test_scene_values_can_be_changed_from_the_command_line(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    common = ["--model", "viscous", "--t-end", "0.05", "--sample", "0.05", "--out", str(tmp_path)]
    run(common + ["--json", str(a)])
    run(common + ["--json", str(b), "--set", "curves.cortex.tension.gamma=125.0"])
    ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
    # half the cortical tension: the Laplace pressure (γ_mem + γ_cortex)/r drops from 29 to 16.5
    assert abs(jb["pressure_jump_initial"] / ja["pressure_jump_initial"] - 16.5 / 29.0) < 0.02
    r = launch([ROOT / "demos" / "bleb.py", "--out", tmp_path, "--set", "links.0.k=-3"])
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "links.k" in r.stderr


@pytest.mark.parametrize("args, name", [(["--progress", "-1"], "progress"), (["--t-end", "inf"], "t-end"),
                                        (["--dt", "0"], "dt"), (["--sample", "0"], "sample"),
                                        (["--model", "solid"], "--model"),
                                        (["--output-every", "0.07"], "output-every"),
                                        (["--set", "fluid"], "set"), (["--set", "fluid.N=63"], "fluid.N")])
def test_bad_input(tmp_path, args, name):
    r = launch([ROOT / "demos" / "bleb.py", "--out", tmp_path, *args])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0]


def test_largest_bleb_pressure():
    balance = load_script(ROOT / "demos" / "bleb_balance.py")  # a demo script, not a package module
    cap_pressure, largest_bleb_pressure = balance.cap_pressure, balance.largest_bleb_pressure
    dp, a, l0 = largest_bleb_pressure(load_scene(ROOT / "demos" / "bleb_viscous.toml"))
    assert abs(a - 10 * math.sin(11 * math.pi / 160)) < 1e-12 and abs(l0 - 2 * 10 * 11 * math.pi / 160) < 1e-12
    half_circle = (40 + 4 * (math.pi * a / l0 - 1)) / a  # the two branches meet at the half-circle
    assert abs(cap_pressure(a, a, l0, 40, 4) - half_circle) < 1e-12
    assert abs(cap_pressure(a, a, l0, 40, 4, major=True) - half_circle) < 1e-12
    assert half_circle <= dp < 1.01 * half_circle
    assert dp < 29.0  # below the cell's initial pressure jump: with Table 1 a viscous bleb cannot stop
