"""The convergence study and the torque test, in their short forms."""

import json
from pathlib import Path

import pytest
from helpers import launch

ROOT = Path(__file__).resolve().parent.parent


def run(script, args, nproc=1):
    r = launch([ROOT / "demos" / script, *args], nproc)
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("conv")
    out = {}
    for nproc in (1, 2):
        path = tmp / f"c{nproc}.json"
        run("convergence.py", ["--quick", "--out", str(tmp / f"out{nproc}"), "--json", str(path)], nproc)
        out[nproc] = json.loads(path.read_text())
    return out, tmp


def test_convergence_quick_decreases_and_energy_model_wins(quick):
    results, tmp = quick
    res = results[1]
    for model in ("neo-hookean", "spring"):
        rows = res[model]["rows"]
        assert [r["N"] for r in rows] == [32, 64]
        for r in rows:
            assert {"N", "h", "L2", "Linf", "wall_s"} <= set(r)
        assert rows[1]["L2"] < rows[0]["L2"] and rows[1]["Linf"] < rows[0]["Linf"]
    # measured from N = 32 to 64: L2 orders 2.19 (neo-Hookean) and 1.80 (spring)
    assert res["neo-hookean"]["order"] > 1.8 and res["spring"]["order"] > 1.4
    for e, s in zip(res["neo-hookean"]["rows"], res["spring"]["rows"]):
        assert e["L2"] < s["L2"] / 3 and e["Linf"] < s["Linf"] / 3
    for name in ("convergence.csv", "convergence.md", "error_vs_time.png", "error_vs_h.png", "error_vs_wall.png"):
        assert (tmp / "out1" / name).stat().st_size > 0


def test_convergence_parallel_matches_serial(quick):
    results, _ = quick
    for model in ("neo-hookean", "spring"):
        for a, b in zip(results[1][model]["rows"], results[2][model]["rows"]):
            assert b["ranks"] == 2
            assert abs(a["L2"] - b["L2"]) <= 1e-9 * a["L2"] and abs(a["Linf"] - b["Linf"]) <= 1e-9 * a["Linf"]


def test_torque_short(tmp_path):
    path, path2 = tmp_path / "t.json", tmp_path / "t2.json"
    run("torque.py", ["--N", "32", "--t-end", "0.02", "--out", str(tmp_path), "--json", str(path)])
    run("torque.py", ["--N", "32", "--t-end", "0.02", "--out", str(tmp_path / "p"), "--json", str(path2)], nproc=2)
    res = json.loads(path.read_text())
    par = json.loads(path2.read_text())
    for model in ("linear", "neo-hookean"):  # the angular displacement is the same on 2 ranks
        a, b = res[model]["runs"][0]["history"]["q_theta"], par[model]["runs"][0]["history"]["q_theta"]
        assert max(abs(x - y) for x, y in zip(a, b)) <= 1e-9 * max(a)
    assert abs(res["linear"]["max_torque"] - par["linear"]["max_torque"]) <= 1e-6 * res["linear"]["max_torque"]
    lin, nh = res["linear"], res["neo-hookean"]
    # neo-Hookean: rounding level; linear: measured 4.9e-9 (3.7e-5 of |F|R) at N = 32
    assert nh["runs"][0]["max_torque_relative"] < 1e-11
    assert lin["runs"][0]["max_torque_relative"] > 1e-6
    assert lin["max_torque"] > 1e6 * nh["max_torque"]
    assert {"max_torque", "max_q_theta"} <= set(lin) and {"max_torque", "max_q_theta"} <= set(nh)
    assert (tmp_path / "torque.png").stat().st_size > 0 and (tmp_path / "rotational_flow.png").stat().st_size > 0


def test_convergence_in_three_d_quick(tmp_path):
    """The ball's study (N = 16, 24): the error falls at about second order, the spring model refused."""
    path = tmp_path / "c3.json"
    run("convergence.py", ["--dim", "3", "--quick", "--models", "neo-hookean", "--t-end", "0.02",
                           "--out", str(tmp_path / "out"), "--json", str(path)], 1)
    res = json.loads(path.read_text())["neo-hookean"]
    (a, b) = res["rows"]
    assert res["dim"] == 3 and b["L2"] < a["L2"] and 1.2 < res["order"] < 3.5
    r = launch([ROOT / "demos" / "convergence.py", "--dim", "3", "--quick", "--out", str(tmp_path / "o2")])
    assert r.returncode == 2 and "models" in r.stderr and "Traceback" not in r.stderr
