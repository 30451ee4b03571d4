"""The studies in benchmarks/ in their short forms: they run, and their tables say what they should."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from helpers import launch

from fem_poroib.cli import load_script
from fem_poroib.errors import ParameterError
from fem_poroib.scene import build, load_scene

ROOT = Path(__file__).resolve().parent.parent


def bench(script, *args):
    r = launch([ROOT / "benchmarks" / script, *args], timeout=600)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_crawl_dt_short_converges(tmp_path):
    path = tmp_path / "dt.json"
    bench("crawl_dt.py", "--model", "elastic", "--dt", "0.25", "--periods", "0.2", "--json", str(path))
    (row,) = json.loads(path.read_text())["rows"]
    assert row["stable"] and row["stable_half"] and row["relative"] < 0.05


def test_crawl_sensitivity_short(tmp_path):
    path = tmp_path / "s.json"
    out = bench("crawl_sensitivity.py", "--model", "elastic", "--periods", "0.2", "--only", "scene (our reading)",
                "A x 2", "--json", str(path))
    rows = {r["variant"]: r for r in json.loads(path.read_text())["rows"]}
    assert "| A x 2 |" in out
    # twice the active tension, about twice the traction on the substrate
    ratio = rows["A x 2"]["mean_abs_traction"] / rows["scene (our reading)"]["mean_abs_traction"]
    assert 1.8 < ratio < 2.2


def test_bleb_studies_short(tmp_path):
    path = tmp_path / "dt.json"
    bench("bleb_dt.py", "--model", "viscous", "--dt", "1e-4", "--t-end", "0.02", "--sample", "0.01", "--jobs", "2",
          "--json", str(path))
    (row,) = json.loads(path.read_text())["rows"]
    assert row["stable"] and row["max_difference_of_max"] < 0.01
    out = bench("bleb_sensitivity.py", "--model", "viscous", "--reading", "literal", "--t-end", "0.02",
                "--only", "Table 1", "k_attach cortex/mem x 2", "--jobs", "2")
    assert out.count("| Table 1 |") == 1 and "| k_attach cortex/mem x 2 |" in out and "viscous, literal" in out


def test_stability_quick_predicts_the_measured_limit(tmp_path):
    """Predicted Δt_max (UFL Hessian, lumped mass, ξ) within 25% of the bisection on small hard cases;
    the implicit run at an accuracy-set step completes and agrees with the explicit one."""
    path = tmp_path / "stability.json"
    bench("stability.py", "--quick", "--json", str(path), "--png", str(tmp_path / "stability.png"))
    cases = json.loads(path.read_text())["cases"]
    assert len(cases) == 3 and (tmp_path / "stability.png").is_file()
    for c in cases:
        assert c["dt_stable"] < c["dt_unstable"] <= 1.021 * c["dt_stable"]
        assert 0.75 <= c["ratio"] <= 1.25, c
        # the accuracy-set step (1/20 of half the slowest time) is ~10x the limit at N = 32; gmsh 4.13's
        # mesh (Debian 13) has a 4% larger limit than gmsh 4.8's, so "well above" is asserted as 5x
        assert c["implicit_failure"] is None and c["dt_implicit"] >= 5 * c["dt_measured"]
        assert c["implicit_vs_explicit"] < 1e-2
    assert min(c["min_angle_deg"] for c in cases) < 15.0  # the bad mesh is bad


def test_work_precision_quick(tmp_path):
    """The report's interface: rows per integrator with N, dt, L2, wall_s; the headline keys (the integrators
    of the documented commands, backward Euler for the order and rkc2-layer for its own path; the schemes
    themselves are tested in test_integrators.py)."""
    path = tmp_path / "wp.json"
    only = ["explicit-euler", "backward-euler", "sdirk2", "rkc2-layer", "rkc2 (rtol)", "rkc2-split (rtol)",
            "sdirk2 (rtol)"]
    bench("work_precision.py", "--quick", "--only", *only, "--repeats", "1", "--json", str(path), "--csv",
          str(tmp_path / "wp.csv"), "--png", str(tmp_path / "wp.png"))
    report = json.loads(path.read_text())
    assert set(report["rows"]) == set(only)
    sweeps = ("rkc2 (rtol)", "rkc2-split (rtol)", "sdirk2 (rtol)")
    for name in sweeps:  # the tolerance sweeps' rows
        assert all({"integrator", "rtol", "N", "L2", "wall_s", "steps", "rejected"} <= set(r)
                   for r in report["rows"][name])
    for name, rows in report["rows"].items():
        assert rows and all({"N", "dt", "L2", "wall_s"} <= set(r) for r in rows)
        assert all(0 < r["L2"] < 0.05 and r["wall_s"] > 0 for r in rows), name
    assert set(report["time_to_L2_1e-4"]) == set(report["rows"])
    # second order: sdirk2 at 0.02 is more accurate than backward Euler at 0.01
    be = {r["dt"]: r["L2"] for r in report["rows"]["backward-euler"]}
    sd = {r["dt"]: r["L2"] for r in report["rows"]["sdirk2"]}
    assert sd[0.02] < 0.2 * be[0.01]
    assert len(report["kernels"]) >= 6 and (tmp_path / "wp.png").is_file()
    assert (tmp_path / "wp.csv").read_text().startswith("integrator,N,dt,rtol,L2")


def test_guard_cost_quick(tmp_path):
    """The state check's speed part is measured (the copy-and-count pass against a plain copy: a time
    that may round to zero, a share of the step below 10%)."""
    path = tmp_path / "g.json"
    bench("guard_cost.py", "--N", "32", "--steps", "20", "--repeats", "3", "--json", str(path))
    (row,) = json.loads(path.read_text())
    assert row["points"] > 300 and row["check_us"] > 0 and 0 <= row["speed_check_share"] < 0.1


def test_tolerance_study_quick(tmp_path):
    """The tolerance study's interface, and its point: rkc2's time error falls with the tolerance."""
    path = tmp_path / "tol.json"
    bench("tolerance.py", "--quick", "--only", "rkc2", "explicit-euler", "--json", str(path))
    report = json.loads(path.read_text())
    rows = {(r["integrator"], r["rtol"]): r for r in report["rows"]}
    assert {"L2", "L2_time", "wall_s", "steps", "rejected", "dt_min", "dt_max"} <= set(rows["rkc2", 1e-3])
    assert 3 < rows["rkc2", 1e-3]["L2_time"] / rows["rkc2", 1e-4]["L2_time"] < 30
    assert report["references"]["32"]["L2_spatial"] > 0


def test_implicit_cost_quick(tmp_path):
    """The implicit path's cost: forward Euler and SDIRK2 on both force paths, the solver's time split."""
    path = tmp_path / "implicit.json"
    bench("implicit_cost.py", "--quick", "--json", str(path))
    rows = json.loads(path.read_text())["rows"]
    assert [(r["integrator"], r["path"]) for r in rows] == [("explicit-euler", "compiled"), ("sdirk2", "compiled"),
                                                            ("sdirk2", "dolfinx")]
    compiled, dolfinx = rows[1], rows[2]
    assert compiled["block_size"] == dolfinx["block_size"] == 2 and compiled["factorizations"] == 1
    assert math.isclose(compiled["L2"], dolfinx["L2"], rel_tol=1e-8)  # the same Hessian on both paths
    assert compiled["substitute_s"] > 0 and compiled["factorise_s"] > 0


def test_pareto_quick(tmp_path):
    """The front's interface: every point's errors split, the front non-dominated, the targets answered."""
    path = tmp_path / "pareto.json"
    bench("pareto.py", "--quick", "--json", str(path), "--png", str(tmp_path / "pareto.png"))
    report = json.loads(path.read_text())
    rows = report["rows"]
    assert {"problem", "dim", "N", "integrator", "rtol", "dt", "L2_total", "L2_time", "L2_space", "wall_s"} <= set(rows[0])
    assert {r["dim"] for r in rows} == {2, 3} and all(0 < r["L2_time"] < r["L2_space"] for r in rows)
    for dim, front in report["front"].items():
        points = [r for r in rows if r["dim"] == int(dim) and not r["cancels"]]
        for f in front:  # no point whose parts do not cancel is better in both
            assert not any(r["wall_s"] < f["wall_s"] and r["L2_total"] < f["L2_total"] for r in points)
    best = report["targets"]["2"]["0.001"]["best"]
    assert best is not None and max(best["L2_total"], best["L2_time"], best["L2_space"]) <= 1e-3
    assert (tmp_path / "pareto.png").stat().st_size > 10_000


def test_pareto_cancellation_is_not_recommended():
    """A total below its parts (the time error cancelling the spatial one) is flagged and meets no target its
    parts miss: the measured forward-Euler point at N = 128 (total 9.7e-6 from parts 3.5e-5 and 3.4e-5)."""
    pareto = load_script(ROOT / "benchmarks" / "pareto.py")
    row = {"L2_total": 9.7e-6, "L2_time": 3.5e-5, "L2_space": 3.36e-5, "wall_s": 3.5, "integrator": "heun", "N": 128}
    assert pareto.cancels(row["L2_total"], row["L2_time"], row["L2_space"])
    assert not pareto.meets(row, 1e-5) and pareto.meets(row, 1e-4)
    assert not pareto.cancels(4.0e-5, 1.0e-5, 3.4e-5)  # parts adding up, none cancelling
    assert pareto.cheapest([row], 1e-5) == (None, None)


def test_ib2d_case_quick(tmp_path):
    """The case written for IB2d is fem_poroib's spring network in IB2d's terms: IB2d's spring formula times
    its ds gives the spring model's nodal forces, its poroelastic velocity f/(mu alpha) gives F/(xi dA)."""
    path = tmp_path / "ib2d.json"
    bench("ib2d.py", "--quick", "--json", str(path))
    (case,) = json.loads(path.read_text())["cases"]
    assert case["N"] == 32 and case["springs"] > 2 * case["points"]
    assert case["force_difference"] < 1e-9 and case["drag_difference"] < 1e-9  # rounding of L - RL at strain 1e-4
    assert case["files"] == ["disk.poroelastic", "disk.spring", "disk.vertex", "input2d"]


def test_scene_accuracy_quick(tmp_path):
    path, kept = tmp_path / "scenes.json", tmp_path / "runs"
    bench("scene_accuracy.py", "--quick", "--jobs", "2", "--runs", str(kept), "--json", str(path))
    report = json.loads(path.read_text())
    rows = report["rows"]
    assert {"scene", "observable", "resolution", "rtol", "value", "reference", "error", "wall_s"} <= set(rows[0])
    assert {r["observable"] for r in rows} == {"pressure_jump_change_percent", "tip_um", "peak_time_s"}
    for r in rows:  # the reference is the tightest tolerance; every error is measured against it
        assert r["is_reference"] == (r["rtol"] == 1e-3) and math.isclose(r["error"], abs(r["value"] - r["reference"])
                                                                        / abs(r["reference"]))
    assert report["needs"]["bleb"]["tip_um"]["0.01"]["why"]  # one resolution: the reference cannot tell
    study = load_script(ROOT / "benchmarks" / "scene_accuracy.py")  # the figure from reports (in this process)
    assert study.main(["--plot", str(path), "--png", str(tmp_path / "scenes.png")]) == 0
    assert (tmp_path / "scenes.png").stat().st_size > 10_000
    # a study taken in parts: the summaries kept in the folder, and the runs of a report, are not run again
    summaries = sorted(kept.glob("bleb_267_64_*_0.1s_0.01.json"))
    assert len(summaries) == 2
    again = tmp_path / "again.json"
    assert study.main(["--quick", "--runs", str(kept), "--json", str(again)]) == 0
    assert json.loads(again.read_text())["rows"] == rows  # the same runs' numbers, wall times too
    for f in summaries:
        f.write_text("{}")  # no summary now: read, it would fail
    assert study.main(["--quick", "--resume", str(path), "--runs", str(kept), "--json", str(again)]) == 0
    assert json.loads(again.read_text())["rows"] == rows
    with pytest.raises(ParameterError, match="^runs: holds a file that is not a summary"):
        study.main(["--quick", "--runs", str(kept)])
    for bad in (tmp_path / "none.json", summaries[0]):
        with pytest.raises(ParameterError, match="^resume: must be a report this script wrote"):
            study.main(["--quick", "--resume", str(bad)])
    assert report["cut_edge"] == "points"  # a study of the arc cut does not go on from it
    with pytest.raises(ParameterError, match="^resume: holds runs of links.cut_edge = 'points', not of --cut-edge arc"):
        study.main(["--quick", "--cut-edge", "arc", "--resume", str(path)])


def test_scene_accuracy_reference_and_needs():
    """The reference is the finest resolution's tightest tolerance; a need is answered only where the
    reference's own change from the next-coarser resolution is below it; the peak is refined by a parabola."""
    study = load_script(ROOT / "benchmarks" / "scene_accuracy.py")
    runs = {("coarse", 1e-2): {"values": {"x": 1.05}, "wall_s": 1.0, "steps": 10},
            ("coarse", 1e-3): {"values": {"x": 1.02}, "wall_s": 2.0, "steps": 20},
            ("fine", 1e-3): {"values": {"x": 1.0}, "wall_s": 9.0, "steps": 40}}
    rows, refs = study.rows_of("demo", runs, ["coarse", "fine"])
    assert refs["x"]["value"] == 1.0 and math.isclose(refs["x"]["reference_change"], 0.02)
    answer = study.needs(rows, refs, ("coarse", 1e-2))
    assert math.isclose(answer["x"]["scene"]["error"], 0.05)
    assert answer["x"]["0.01"]["cheapest"] is None and "cannot tell" in answer["x"]["0.01"]["why"]  # 2% > 1%
    t = np.linspace(0, 1, 11)
    assert math.isclose(study.peak_time(t, -(1 - (t - 0.43) ** 2)), 0.43)  # a parabola's peak, between samples
    # three levels of an h² error, 1 + 0.15 h²: Richardson recovers 1 and the order 2 from the ratio of the changes
    runs = {(level, 1e-3): {"values": {"x": 1 + 0.15 * 4.0 ** -k}, "wall_s": 10.0 ** k, "steps": 1}
            for k, level in enumerate(("a", "b", "c"))}
    rows, refs = study.rows_of("demo", runs, ["a", "b", "c"])
    assert math.isclose(refs["x"]["extrapolated"], 1.0) and math.isclose(refs["x"]["observed_order"], 2.0)
    answer = study.needs(rows, refs, ("a", 1e-3))
    assert answer["x"]["0.01"]["cheapest"]["resolution"] == "c"  # 0.15/16 = 0.94% off: only the finest is within
    runs[("c", 1e-3)]["values"]["x"] = 1.2  # changes of two signs: no extrapolation
    assert study.rows_of("demo", runs, ["a", "b", "c"])[1]["x"]["extrapolated"] is None


def test_bleb_cut_counts_the_links_the_scene_cuts():
    """The study's count of cut points and its narrowed and widened sectors are the links the scene
    builder removes (the viscous scene: the poroelastic one's links, without its network)."""
    cut = load_script(ROOT / "benchmarks" / "bleb_cut.py")
    for points, sector_cut in ((267, 18), (534, 37)):
        counts = []
        for s in cut.sectors(points):
            scene = load_scene(ROOT / "demos" / "bleb_viscous_per_point.toml",
                               [("curves.membrane.points", str(points)), ("curves.cortex.points", str(points)),
                                ("links.0.remove_sector", repr(s))])
            n, ratio = cut.cut_ratio(points, s)
            assert points - build(scene).links[0].n_links == n
            assert math.isclose(ratio, n * (2 * math.pi / points) / (2 * cut.SECTOR))
            counts.append(n)
        assert counts == [sector_cut - 2, sector_cut, sector_cut + 2]  # one point fewer, more, on each side


def test_bleb_cut_correction_recovers_a_smooth_limit():
    """Levels whose values are a limit plus an h² term plus the cut's term: uncorrected they do not
    extrapolate, corrected they give the limit and the order 2; a run between the levels is predicted."""
    cut = load_script(ROOT / "benchmarks" / "bleb_cut.py")
    study = load_script(ROOT / "benchmarks" / "scene_accuracy.py")
    slope, limit = -40.0, -22.0
    runs = {}
    for points, N in [*study.BLEB_LEVELS[:3], (1602, 384)]:
        h = 267 / points
        value = limit + 0.8 * h ** 2 + slope * (cut.cut_ratio(points)[1] - 1)
        label = f"{points} points, {N}²"
        runs[label, points, N, 1e-2] = {"values": {"x": value}, "wall_s": 1.0, "steps": 1}
    rows, refs, raw = cut.corrected(runs, {"x": {"slope": slope}})
    assert raw["x"]["extrapolated"] is None  # the cut's term changes sign between the levels
    assert math.isclose(refs["x"]["extrapolated"], limit) and math.isclose(refs["x"]["observed_order"], 2.0)
    between = next(r for r in rows if not r["on_level"])
    assert math.isclose(between["predicted"]["x"], between["corrected"]["x"])
    nxt = refs["x"]["next_level"]  # the fourth level, as it would be run (its cut's term put back)
    assert nxt["resolution"] == "2136 points, 512²"
    assert math.isclose(nxt["value"], limit + 0.8 / 64 + slope * (cut.cut_ratio(2136)[1] - 1))
    runs["2136 points, 512²", 2136, 512, 1e-2] = {"values": {"x": nxt["value"]}, "wall_s": 1.0, "steps": 1}
    rows, refs, _ = cut.corrected(runs, {"x": {"slope": slope}}, levels=3)  # the fourth level run: a check
    fourth = next(r for r in rows if r["points"] == 2136)
    assert not fourth["on_level"] and math.isclose(fourth["predicted"]["x"], fourth["corrected"]["x"])
    assert "next_level" not in refs["x"]
    assert math.isclose(cut.corrected(runs, {"x": {"slope": slope}})[1]["x"]["extrapolated"], limit)  # from all four


def test_bleb_cut_quick(tmp_path):
    path, kept = tmp_path / "cut.json", tmp_path / "runs"
    bench("bleb_cut.py", "--quick", "--jobs", "2", "--runs", str(kept), "--json", str(path))
    report = json.loads(path.read_text())
    assert [r["cut_points"] for r in report["sensitivity"]["runs"]] == [16, 18, 20]
    s = report["sensitivity"]["slopes"]["pressure_jump_change_percent"]
    lo, _, hi = (r["values"]["pressure_jump_change_percent"] for r in report["sensitivity"]["runs"])
    assert math.isclose(s["slope"], (hi - lo) / (report["sensitivity"]["runs"][2]["ratio"]
                                                   - report["sensitivity"]["runs"][0]["ratio"]))
    for r in report["rows"]:  # the committed report's runs, each corrected by the slopes measured
        for name, v in r["values"].items():
            slope = report["sensitivity"]["slopes"][name]["slope"]
            assert math.isclose(r["corrected"][name], v - slope * (r["ratio"] - 1))
    study = load_script(ROOT / "benchmarks" / "bleb_cut.py")  # the arc cut's runs against the correction
    committed = json.loads((ROOT / "benchmarks" / "reports" / "scene_accuracy_bleb.json").read_text())
    arc = tmp_path / "arc.json"
    arc.write_text(json.dumps(committed | {"cut_edge": "arc"}))
    png = tmp_path / "cut.png"
    assert study.main(["--quick", "--runs", str(kept), "--arc", str(arc), "--json", str(path), "--png", str(png)]) == 0
    assert png.stat().st_size > 10_000
    again = json.loads(path.read_text())
    assert {r["observable"] for r in again["arc"]} == set(again["references"])
    for r in again["arc"]:  # against the extrapolation, or where there is none the finest corrected run
        ref = again["references"][r["observable"]]
        x = ref["value"] if ref["extrapolated"] is None else ref["extrapolated"]
        assert r["against"] == ("the corrected extrapolation" if ref["extrapolated"] is not None else
                                f"the corrected run at {ref['resolution']}")
        assert math.isclose(r["error_vs_corrected_extrapolation"], abs(r["value"] - x) / abs(x))
    with pytest.raises(ParameterError, match="^arc: must be a report of scene_accuracy.py --cut-edge arc"):
        study.main(["--quick", "--runs", str(kept), "--arc", str(ROOT / "benchmarks" / "reports" /
                                                                   "scene_accuracy_bleb.json")])
    with pytest.raises(ParameterError, match="^report: must be of the points' cut"):
        study.main(["--quick", "--runs", str(kept), "--report", str(arc)])


def test_surface_cost_quick(tmp_path):
    path = tmp_path / "surface.json"
    bench("surface_cost.py", "--quick", "--json", str(path))
    report = json.loads(path.read_text())
    rows = {r["force"]: r for r in report["forces"]["rows"]}
    assert {f"surface tension, {p}" for p in ("compiled", "dolfinx")} <= set(rows)
    assert rows["surface tension, compiled"]["cells"] > 1000 and all(r["ns_per_cell"] > 0 for r in rows.values())
    step = report["step"]["ms_per_step"]
    assert step["step"] > 0 and {"force", "spread", "stokes", "interpolate", "update"} <= set(step)


def test_bleb_scaling_quick(tmp_path):
    """The scaling study's short form: both dimensions, both parameters, a power law fitted to each."""
    path = tmp_path / "scaling.json"
    out = bench("bleb_scaling.py", "--quick", "--json", str(path), "--png", str(tmp_path / "scaling.png"))
    rows = json.loads(path.read_text())["rows"]
    assert [(r["dim"], r["parameter"]) for r in rows] == [(2, "stiffness"), (2, "permeability"), (3, "stiffness"),
                                                           (3, "permeability")]
    for r in rows:
        assert len(r["values"]) == len(r["expansion_times"]) == 2 and math.isfinite(r["exponent"])
        assert all(0 < t <= 0.1 for t in r["expansion_times"])
    assert "3-D permeability: exponent" in out and (tmp_path / "scaling.png").stat().st_size > 10_000
