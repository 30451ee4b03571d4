"""The blebbing cell in 3-D (demos/bleb3d.py): its measures against constructed shapes, and the quick forms of
both initiations in both cytoplasms, alike on 1 and 2 ranks."""

import json
import math

import numpy as np
import pytest
from helpers import ROOT, launch
from mpi4py import MPI
from scipy.integrate import quad

from fem_poroib import meshes
from fem_poroib.cli import load_script
from fem_poroib.structures import Surface

bleb3d = load_script(ROOT / "demos" / "bleb3d.py")
R, THETA, H = 9.99, 0.3, 1.2  # the cortex's sphere, the bump's half-angle and height


def bump(theta):
    """A smooth bleb on the sphere: r = R + H (1 − (θ/Θ)²)² inside the cone θ < Θ."""
    return np.where(theta < THETA, H * (1 - (theta / THETA) ** 2) ** 2, 0.0)


def test_the_measures_of_a_constructed_bleb():
    center = np.full(3, 15.0)
    s = Surface(meshes.sphere_surface(MPI.COMM_SELF, R=R, center=tuple(center), h=0.3))
    x, triangles = s.triangles()
    r = x - center
    theta = np.arccos(np.clip(r[:, 0] / np.linalg.norm(r, axis=1), -1, 1))
    X = center + r * ((R + bump(theta)) / np.linalg.norm(r, axis=1))[:, None]
    height, width, volume = bleb3d.bleb_shape(X, triangles, center, np.array([1.0, 0.0, 0.0]), R)
    # the node nearest the axis is within h/R of it, where the bump is 2H (θ/Θ)² ≤ 0.024 below its top
    assert H - 0.025 < height <= H
    # the foot: where the bump exceeds LEAVES of its height, (1 − (θ/Θ)²)² = LEAVES
    foot = THETA * math.sqrt(1 - math.sqrt(bleb3d.LEAVES))
    assert width == pytest.approx(2 * R * math.sin(foot), rel=0.03)
    # the bleb's volume within that foot: 2π ∫ ((R + b)³ − R³)/3 sin θ dθ
    exact = 2 * math.pi * quad(lambda t: ((R + bump(t)) ** 3 - R**3) / 3 * math.sin(t), 0, foot)[0]
    assert volume == pytest.approx(exact, rel=0.03)
    whole = 2 * math.pi * quad(lambda t: ((R + bump(t)) ** 3 - R**3) / 3 * math.sin(t), 0, THETA)[0]
    assert volume < whole  # the foot below a tenth of the height is not counted
    assert bleb3d.bleb_shape(center + r, triangles, center, np.array([1.0, 0.0, 0.0]), R)[1:] == (0.0, 0.0)


def test_solid_angles_cover_the_sphere_and_the_sphere_fit_is_exact():
    s = Surface(meshes.sphere_surface(MPI.COMM_SELF, R=2.0, center=(1.0, 2.0, 3.0), h=0.4))
    x, triangles = s.triangles()
    r = x - np.array([1.0, 2.0, 3.0])
    omega = bleb3d.solid_angles(r[triangles[:, 0]], r[triangles[:, 1]], r[triangles[:, 2]])
    assert np.all(omega > 0) and omega.sum() == pytest.approx(4 * math.pi, rel=1e-12)
    center, radius = bleb3d.fit_sphere(x)
    assert np.allclose(center, [1.0, 2.0, 3.0], atol=1e-9) and radius == pytest.approx(2.0, rel=1e-9)


def test_the_pressure_is_read_trilinearly_and_periodically():
    from fem_poroib.fluid import FluidCoupling

    N, L = 8, 4.0
    fluid = FluidCoupling.build(N, mu=1.0, L=L, dim=3, layout="replicated")
    g = np.arange(N) * L / N
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    p = 1.0 + 2 * x - 0.5 * y + 0.25 * z
    pts = np.array([[0.3, 1.1, 2.7], [1.9, 0.2, 0.8]])
    assert np.allclose(fluid.probe(p, pts), 1.0 + 2 * pts[:, 0] - 0.5 * pts[:, 1] + 0.25 * pts[:, 2])
    wave = np.sin(2 * np.pi * x / L)
    assert fluid.probe(wave, np.array([[L - 1e-12, 0.0, 0.0]]))[0] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("model", ["viscous", "poroelastic"])
@pytest.mark.parametrize("init", ["ablation", "detachment"])
def test_the_quick_forms_run_alike_on_one_and_two_ranks(tmp_path, model, init):
    from concurrent.futures import ThreadPoolExecutor

    def run(nproc):  # the serial and the 2-rank run side by side (their wall times are not compared)
        files = ["--output", tmp_path / "files"] if nproc == 1 else []  # ParaView files, on one of the two
        return launch([ROOT / "demos" / "bleb3d.py", "--model", model, "--init", init, "--quick", "--t-end", "0.1",
                       "--sample", "0.02", "--out", tmp_path / f"{nproc}", *files], nproc=nproc, timeout=300)

    with ThreadPoolExecutor(2) as pool:
        done = list(pool.map(run, (1, 2)))
    results = []
    for nproc, r in zip((1, 2), done):
        assert r.returncode == 0, r.stderr[-3000:]
        results.append(json.loads((tmp_path / f"{nproc}" / f"bleb3d_{model}_{init}_quick.json").read_text()))
    one, two = results
    from fem_poroib.io import load_run

    run = load_run(tmp_path / "files")  # the run loader reads the surfaces' series back
    assert len(run) == 6 and run.structures["membrane"].kind == "surface"
    assert np.isclose(run.times[-1], 0.1) and (model == "viscous") == ("cytoskeleton" not in run.structures)
    for key in ("height_um", "base_width_um", "bleb_volume_um3", "p_bleb_final", "p_far_final", "volume_change"):
        assert two[key] == pytest.approx(one[key], rel=1e-8, abs=1e-10), key
    for key in ("height_um", "bleb_volume_um3"):
        assert np.allclose(two["history"][key], one["history"][key], rtol=1e-8, atol=1e-10)
    assert one["height_um"] > 0.05 and one["bleb_volume_um3"] > 0 and abs(one["volume_change"]) < 1e-3
    assert {"model", "init", "height_um", "base_width_um", "bleb_volume_um3", "expansion_time_s", "volume_change",
            "wall_s"} <= set(one)
    if (model, init) != ("viscous", "ablation"):
        return
    # past one machine: the grid in x–y pencils on 4 ranks (a 2 x 2 grid of ranks), its fluid files too
    r = launch([ROOT / "demos" / "bleb3d.py", "--model", model, "--init", init, "--quick", "--t-end", "0.1",
                "--sample", "0.02", "--out", tmp_path / "4", "--set", "fluid.layout=pencils", "--output",
                tmp_path / "pencils"], nproc=4, oversubscribe=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    four = json.loads((tmp_path / "4" / f"bleb3d_{model}_{init}_quick.json").read_text())
    for key in ("height_um", "base_width_um", "bleb_volume_um3", "p_bleb_final", "p_far_final", "volume_change"):
        assert four[key] == pytest.approx(one[key], rel=1e-8, abs=1e-10), key
    for key in ("height_um", "bleb_volume_um3", "p_bleb"):
        assert np.allclose(four["history"][key], one["history"][key], rtol=1e-8, atol=1e-10)
    pencils = load_run(tmp_path / "pencils")
    assert len(list((tmp_path / "pencils").glob("fluid_0005_p*.vti"))) == 4
    for name, whole in run.fluid(5).items():
        assert np.allclose(pencils.fluid(5)[name], whole, rtol=0, atol=1e-10 * np.abs(whole).max()), name


def test_bad_plot_inputs_are_one_line(tmp_path):
    (tmp_path / "other.json").write_text('{"a": 1}')
    for path, why in ((tmp_path / "none.json", "FileNotFoundError"), (tmp_path / "other.json", "model, init")):
        r = launch([ROOT / "demos" / "bleb3d.py", "--plot", path, "--out", tmp_path], timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr[-2000:]
        assert r.stderr.startswith("bleb3d.py: error: plot: must be JSON summaries this demo wrote") and why in r.stderr
