"""The blebbing cell (Sec. 4.1) in short runs: the bleb starts where the links were cut."""

import json
from pathlib import Path

import pytest
from helpers import launch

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
def test_poroelastic_bleb_runs(tmp_path, nproc):
    path = tmp_path / "p.json"
    run(["--model", "poroelastic", "--t-end", "0.01", "--dt", "4e-5", "--sample", "0.005", "--out", str(tmp_path),
         "--json", str(path)], nproc)
    s = json.loads(path.read_text())
    assert s["steps"] == 250 and s["ranks"] == nproc
    assert abs(s["pressure_jump_initial"] / 29.0 - 1) < 0.1 and s["pressure_drop_peak"] < 0


@pytest.mark.parametrize("args, name", [(["--progress", "-1"], "progress"), (["--t-end", "inf"], "t-end"),
                                        (["--dt", "0"], "dt"), (["--sample", "0"], "sample"),
                                        (["--model", "solid"], "--model")])
def test_bad_input(tmp_path, args, name):
    r = launch([ROOT / "demos" / "bleb.py", "--out", tmp_path, *args])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0]
