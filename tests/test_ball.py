"""The 3-D contracting ball in a shear flow: the poroelastic ball shrinks, the immersed one cannot."""

import json
from pathlib import Path

import pytest
from helpers import launch, launch_each

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "demos" / "ball_in_flow.py"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ball")
    out = {}
    for model in ("poroelastic", "immersed"):
        path = tmp / f"{model}.json"
        extra = ["--output", str(tmp / "pv")] if model == "poroelastic" else []
        r = launch([DEMO, "--model", model, "--N", "16", "--t-end", "0.3", "--out", str(tmp), "--json", str(path),
                    "--progress", "0", *extra])
        assert r.returncode == 0, r.stderr
        out[model] = json.loads(path.read_text())
    out["paraview"] = sorted(p.name for p in (tmp / "pv").iterdir())
    return out


def test_poroelastic_ball_contracts_towards_its_rest_volume(runs):
    s = runs["poroelastic"]
    assert {"network.xdmf", "network.h5", "fluid.pvd"} <= set(runs["paraview"])
    # measured 53.9% at t = 0.3 (rest state 51.2%): the fluid flows out through the network
    assert s["rest_volume_ratio"] < s["volume_ratio_end"] < 0.6 and s["mean_relative_speed"] > 0.05


def test_immersed_ball_keeps_its_volume_and_both_turn_with_the_flow(runs):
    s = runs["immersed"]
    assert abs(s["volume_ratio_end"] - 1) < 0.01 and s["mean_relative_speed"] < 1e-12  # moves with the fluid
    for m in (runs["poroelastic"], runs["immersed"]):  # both turn the way the shear does (γ̇/2 for a rigid sphere in simple shear)
        assert 0.4 < m["angular_velocity_over_half_shear"] < 1.2


def test_bad_input_is_one_line(tmp_path):
    bad = ((["--N", "15"], "N"), (["--U0", "-1"], "U0"), (["--dt", "0"], "dt"), (["--model", "x"], "--model"),
           (["--shape", "cube"], "--shape"), (["--grid", "slabs"], "--grid"))
    for (args, name), r in zip(bad, launch_each(DEMO, [[*args, "--out", tmp_path] for args, _ in bad])):
        assert r.returncode == 2 and name in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


def test_ellipsoid_in_flow_contracts_and_names_its_files(tmp_path):
    path = tmp_path / "e.json"
    r = launch([DEMO, "--shape", "ellipsoid", "--N", "16", "--t-end", "0.1", "--out", str(tmp_path), "--json", str(path),
                "--progress", "0"])
    assert r.returncode == 0, r.stderr
    s = json.loads(path.read_text())
    assert s["shape"] == "ellipsoid" and s["volume_ratio_end"] < 0.95  # contracting towards g³ = 51%
    assert (tmp_path / "ellipsoid_poroelastic.png").exists()
