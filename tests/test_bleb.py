"""The blebbing cell (Sec. 4.1) in short runs: the bleb starts where the links were cut."""

import json
import math
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest
from helpers import launch, launch_each

from fem_poroib.cli import load_script
from fem_poroib.io.paraview import read_vti

ROOT = Path(__file__).resolve().parent.parent


def run(args, nproc=1):
    r = launch([ROOT / "demos" / "bleb.py", *args], nproc)
    assert r.returncode == 0, r.stderr
    return r


def summary_of(tmp_path, *args, nproc=1):
    path = tmp_path / "s.json"
    run([*args, "--out", str(tmp_path), "--json", str(path), "--progress", "0"], nproc)
    return json.loads(path.read_text())


def test_viscous_bleb_short(tmp_path):
    s = summary_of(tmp_path, "--model", "viscous", "--t-end", "0.2", "--sample", "0.02")
    assert s["reading"] == "per-point" and s["scene"] == "bleb_viscous_per_point.toml"
    # the pressure jump is the Laplace pressure of the two tensions, (40 + 250) / 10 pN/µm²
    assert abs(s["pressure_jump_initial"] / 29.0 - 1) < 0.01
    # the free membrane starts as the arc over the neck chord: 10 (1 - cos 0.2236) = 0.249 µm high
    assert abs(s["tip_initial_um"] - 10 * (1 - math.cos(19 * math.pi / 267))) < 1e-3
    assert abs(s["neck_initial_um"] - 20 * math.sin(19 * math.pi / 267)) < 1e-3
    # the front (at the cut) loses pressure against the rear, and the membrane bulges there
    assert s["pressure_drop_peak"] < 0 and s["tip_um"] > s["tip_initial_um"] + 0.2
    assert abs(s["area_change_percent"]) < 0.05 and s["leak_onset_s"] is None  # the IB membrane keeps its area
    for key in ("pressure_jump_final", "pressure_jump_change_percent", "peak_delay_s", "dt", "steps", "wall_s"):
        assert key in s
    assert (tmp_path / "bleb_viscous_per_point.png").stat().st_size > 0


def test_per_point_viscous_bleb_is_steady_and_peaks_at_once(tmp_path):
    """Table 1 per point (the default): by 5 s the viscous bleb has stopped, the cell's jump has fallen
    by 3-12% (paper: 8%), and the front-rear difference peaked within 0.2 s ("almost immediately").
    Stepped by rkc2 at rtol 1e-3 (257 steps; the samples between them from dense output) rather than the
    scene's 120 000 forward-Euler steps, 27 s of the suite: its jump, -5.16%, is forward Euler's -5.3%
    within the band asserted, and its tip 1.63 against 1.65 µm."""
    s = summary_of(tmp_path, "--model", "viscous", "--t-end", "6", "--sample", "0.01", "--integrator", "rkc2",
                   "--rtol", "1e-3")
    assert -12 < s["pressure_jump_change_percent"] < -3
    assert 0 <= s["tip_growth_um_per_s"] < 0.02 and s["tip_um"] > 1.0  # over 5-6 s
    assert s["peak_delay_s"] < 0.2 and s["leak_onset_s"] is None
    assert abs(s["neck_um"] / s["neck_initial_um"] - 1) < 0.05  # the stiff cortex holds the neck


def test_per_point_poroelastic_peak_comes_later(tmp_path):
    """The poroelastic cell's front-rear peak comes 0.3-1.0 s after the cut (paper: about half a second), with the
    scene's own error-controlled steps, sampled between them."""
    s = summary_of(tmp_path, "--model", "poroelastic", "--t-end", "1.5", "--sample", "0.01")
    assert 0.3 < s["peak_delay_s"] < 1.0
    assert s["pressure_jump_change_percent"] < -5  # the compressed network takes up load at once


def test_leak_onset_is_reported():
    """A membrane that loses more than 0.5% of its area is reported as leaking from then on."""
    bleb = load_script(ROOT / "demos" / "bleb.py")
    fake = type("Rows", (), {})()
    fake.seconds, fake.anchors = {"pressure": 0.0, "regions": 0.0, "samples": 0.0}, 0  # what the samples cost
    fake.knots = []  # every sample measured at a step's end: no spline
    fake.pressure_history = lambda: bleb.Recorder.pressure_history(fake)
    # t, jump, front-rear, tip, neck, membrane area %, cortex area %, longest free segment / h
    fake.rows = [(0.0, 29.0, 0.0, 0.25, 4.43, 0.0, 0.0, 0.5), (1.0, 29.5, -0.4, 3.0, 5.0, -0.2, -5.0, 1.5),
                 (2.0, 30.0, -0.3, 5.0, 6.0, -0.7, -9.0, 3.0), (3.0, 31.0, -0.2, 6.0, 6.5, -2.0, -12.0, 3.5)]
    s = bleb.Recorder.summary(fake)
    assert s["leak_onset_s"] == 2.0 and s["before_leak"]["free_segment_over_h"] == 3.0
    assert abs(s["before_leak"]["pressure_jump_change_percent"] - 100 / 29) < 1e-12
    assert s["tip_growth_um_per_s"] == 1.0 and s["peak_delay_s"] == 1.0 == s["before_leak"]["peak_delay_s"]
    assert any("leaks from t = 2 s" in line for line in bleb.report(s))


def test_pressure_regions_follow_the_curves():
    """Inside the polygon and the distance to a polyline, against direct computations."""
    bleb = load_script(ROOT / "demos" / "bleb.py")
    theta = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    pts = np.random.default_rng(1).uniform(-1, 3, size=(500, 2))
    inside = bleb.inside_polygon(pts, square)
    assert np.array_equal(inside, np.all((pts > 0) & (pts < 2), axis=1))
    d = bleb.distance_to_curve(pts, square)
    box = np.maximum(np.abs(pts - 1) - 1, 0)
    outside_d = np.hypot(box[:, 0], box[:, 1])
    inside_d = np.minimum.reduce([pts[:, 0], pts[:, 1], 2 - pts[:, 0], 2 - pts[:, 1]])
    assert np.allclose(d, np.where(inside, inside_d, outside_d))
    circle = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    for r in (0.1, 0.3):
        assert np.array_equal(bleb.far_from(pts, circle, r), bleb.distance_to_curve(pts, circle) >= r)


def test_the_pressure_regions_are_those_of_every_node():
    """Recorder.regions finds the regions in full on the annulus that holds the curves, then tests again only
    the nodes near the 2h shell until a curve has moved h/8: the same nodes as testing every node,
    at every sample of the cell at rest and while its bleb grows for 0.3 s (both paths taken)."""
    bleb = load_script(ROOT / "demos" / "bleb.py")
    built, sim, recorder = bleb.setup("viscous", "per-point", t_end=0.3)
    for t in np.linspace(0.0, 0.3, 31):
        sim.advance_to(t)
        fast, every = recorder.regions(), recorder.regions_everywhere()
        assert np.array_equal(fast[0], every[0]) and np.array_equal(fast[1], every[1])
        assert fast[0].sum() > 500 and fast[1].sum() > 500
    assert 2 <= recorder.anchors < 31  # found afresh as the curves moved, and between anchors from the last
    annulus = recorder.regions_in_annulus()
    assert np.array_equal(annulus[0], every[0]) and np.array_equal(annulus[1], every[1])
    X = recorder.membrane.X
    assert np.allclose(bleb._distances(recorder.nodes, X), bleb.distance_to_curve(recorder.nodes, X), atol=1e-12)


def test_the_pressure_between_steps_is_read_from_the_steps_ends():
    """The pressure measures of the samples between steps, read from the spline through those at the steps'
    ends about them, against a pressure solve at each sample's interpolated state: the poroelastic cell's
    first 0.4 s, its fastest (the front−rear difference rises to half its peak in 0.08 s), at the scene's
    tolerance; fewer pressure solves than samples."""
    bleb = load_script(ROOT / "demos" / "bleb.py")
    built, sim, recorder = bleb.setup("poroelastic", "per-point", t_end=0.4)
    solved = []

    def at_each_sample(s):  # what a sample cost before: its own pressure solve
        _, p = built.system.pressure()
        inside, outside = recorder.regions_everywhere()
        front, rear = recorder.probe.interpolate(np.stack([p, p]))[:, 0]
        solved.append((p.ravel()[inside].mean() - p.ravel()[outside].mean(), front - rear))

    recorder.observe(sim, every=0.01)
    sim.observe(at_each_sample, every=0.01)
    sim.advance_to(0.4)
    jump, drop = recorder.pressure_history()
    exact_jump, exact_drop = (np.array(c) for c in zip(*solved))
    between = np.isnan(np.array([r[1] for r in recorder.rows]))
    assert between.sum() > 30 and len(recorder.knots) < len(recorder.rows)  # most samples between steps
    assert np.abs(drop - exact_drop).max() < 1e-4 * np.abs(exact_drop).max()
    assert np.abs(jump - exact_jump).max() < 5e-4 * np.abs(exact_jump).max()  # the regions' nodes change by steps
    assert np.array_equal(jump[~between], exact_jump[~between])  # at the run's own states: measured there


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
        assert f"{stem}.pvd" in names and f"{stem}_0002.{'vti' if stem == 'fluid' else 'vtu'}" in names
    assert "cytoskeleton.xdmf" in names and "cytoskeleton.h5" in names and not any(n.startswith(".") for n in names)
    assert json.loads((pv / "bleb_poroelastic_per_point.json").read_text()) == s  # the summary in the run folder
    membrane = meshio.read(pv / "membrane_0002.vtu")
    assert membrane.points.shape == (267, 3) and np.all(np.isfinite(membrane.point_data["stretch"]))
    with h5py.File(pv / "cytoskeleton.h5") as f:
        assert len(f["Function/displacement"]) == 3
    assert np.all(np.isfinite(read_vti(pv / "fluid_0002.vti")["pressure"]))


def test_scene_values_can_be_changed_from_the_command_line(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    common = ["--model", "viscous", "--reading", "literal", "--t-end", "0.05", "--sample", "0.05", "--out", str(tmp_path)]
    run(common + ["--json", str(a)])
    run(common + ["--json", str(b), "--set", "curves.cortex.tension.gamma=125.0"])
    ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
    # half the cortical tension: the Laplace pressure (γ_mem + γ_cortex)/r drops from 29 to 16.5
    assert abs(jb["pressure_jump_initial"] / ja["pressure_jump_initial"] - 16.5 / 29.0) < 0.02
    r = launch([ROOT / "demos" / "bleb.py", "--out", tmp_path, "--set", "links.0.k=-3"])
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "links.k" in r.stderr


BAD = [(["--progress", "-1"], "progress"), (["--t-end", "inf"], "t-end"), (["--dt", "0"], "dt"),
       (["--sample", "0"], "sample"), (["--model", "solid"], "--model"), (["--reading", "x"], "--reading"),
       (["--output-every", "0.075"], "output-every"), (["--set", "fluid"], "set"), (["--set", "fluid.N=63"], "fluid.N")]


def test_bad_input(tmp_path):
    for (args, name), r in zip(BAD, launch_each(ROOT / "demos" / "bleb.py", [["--out", tmp_path, *a] for a, _ in BAD])):
        assert r.returncode == 2 and "Traceback" not in r.stderr, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and name in lines[0], (args, r.stderr)


def test_cap_pressure_against_laplace():
    """The cap's geometry and Laplace pressure against closed forms: the half-circle and a shallow arc."""
    balance = load_script(ROOT / "demos" / "bleb_balance.py")  # a demo script, not a package module
    scene, cut = balance.setup(ROOT / "demos" / "bleb_viscous_literal.toml")
    a = cut.neck0 / 2
    rho, arc, area, pull = balance.cap(a, a)
    assert abs(rho - a) < 1e-12 and abs(arc - math.pi * a) < 1e-12 and abs(area - math.pi * a * a / 2) < 1e-12
    assert abs(pull) < 1e-12  # a half-circle pulls straight out: neither opens nor closes the neck
    half_circle = (40 + 4 * (math.pi * a / cut.free_length - 1)) / a
    assert abs(balance.cap_pressure(cut, a, a) - half_circle) < 1e-12
    assert half_circle <= balance.largest_cap_pressure(cut, cut.neck0) < 1.01 * half_circle
    # the initial arc of the membrane: radius 10, no stretch, T = gamma_mem
    h0 = 10 * (1 - math.cos(cut.theta_neck))
    assert abs(balance.cap_pressure(cut, a, h0) - 40 / 10) < 1e-3


@pytest.mark.parametrize("reading, possible", [("literal", False), ("per_point", True)])
def test_balance_says_whether_a_steady_bleb_exists(reading, possible):
    """Literal Table 1: no steady bleb (the sign test is negative, and no cap holds 29 pN/µm²);
    per point: one where the body's falling jump meets the cap's, a few per cent below 29."""
    balance = load_script(ROOT / "demos" / "bleb_balance.py")
    scene, cut = balance.setup(ROOT / "demos" / f"bleb_viscous_{reading}.toml")
    assert abs(cut.theta_neck - 19 * math.pi / 267) < 1e-12 and abs(cut.free_length - 19 * 20 * math.sin(math.pi / 267)) < 1e-12
    ok, reason, steady = balance.verdict(cut)
    assert ok is possible
    if possible:
        assert cut.sign_test() > 0 and -12 < steady["pressure_jump_change_percent"] < -1
        assert abs(steady["neck_um"] / cut.neck0 - 1) < 0.05
    else:
        assert cut.sign_test() == 104 - 290 and "sign test" in reason and "neck open" in reason
        assert 5.0 < balance.neck_width(cut, 1.0, 0.0) < 6.5  # the soft cortex lets the neck open (measured: 5.7 µm)
