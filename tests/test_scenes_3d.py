"""Scenes in 3-D: [surfaces.NAME] tables, ball networks and links between any two structures
(docs/tutorials/sphere_cell_3d.toml, the example of docs/scenes.md).

A membrane, a cortex that is a ball network's boundary, and the ball are built from one scene; the checks
refuse what cannot work with the number at fault; links balance (eq. 60) and their cut in a cap is the
analytic cone's; 2 ranks give the link forces of 1 to rounding."""

import json
import math
import re
import textwrap

import numpy as np
import pytest
from helpers import ROOT, launch
from mpi4py import MPI

from fem_poroib import meshes
from fem_poroib.errors import ParameterError
from fem_poroib.scene import build, dump_scene, load_scene
from fem_poroib.structures import Surface

CELL = (ROOT / "docs" / "tutorials" / "sphere_cell_3d.toml").read_text()


def scene_file(tmp_path, change=lambda t: t, name="cell.toml"):
    path = tmp_path / name
    path.write_text(change(CELL))
    return path


def test_a_3d_scene_loads_dumps_and_reads_back(tmp_path):
    scene = load_scene(scene_file(tmp_path))
    assert scene.dim == 3 and [s.name for s in scene.surfaces] == ["cortex", "membrane"]
    again = tmp_path / "again.toml"
    again.write_text(dump_scene(scene))
    assert load_scene(again) == scene


@pytest.mark.parametrize("change, message", [
    (lambda t: t.replace("radius = 1.0\nh = 0.1", "radius = 1.0\nh = 0.2"), None),  # refused when built
    (lambda t: t.replace("center = [2.0, 2.0, 2.0]\nradius = 1.0", "center = [3.5, 2.0, 2.0]\nradius = 1.0"),
     r"surfaces\.membrane\.center: with its radius it spans \[2\.5, 4\.5\] x \[1, 3\] x \[1, 3\], outside the "
     r"periodic box \[0, 4\]\^3"),
    (lambda t: t.replace("dim = 3\n", ""), r"surfaces\.cortex: is 3-D in a 2-D scene \(fluid\.dim\)"),
    (lambda t: t.replace("remove_cap = { axis = [0.0, 0.0, 1.0], half_angle = 0.5 }", "remove_sector = 0.5"),
     r"links\[0\]\.remove_sector: is 2-D \(in 3-D: remove_cap\)"),
    (lambda t: t.replace("remove_cap = { axis = [0.0, 0.0, 1.0], half_angle = 0.5 }",
                         "remove_cap = { axis = [0.0, 0.0, 1.0], half_angle = 0.5 }\ncut_edge = \"arc\""),
     r'links\[0\]\.cut_edge: "arc" is 2-D \(remove_cap cuts by points\)'),
    (lambda t: t.replace("remove_cap = { axis = [0.0, 0.0, 1.0]", "remove_cap = { axis = [0.0, 0.0, 0.0]"),
     r"links\.remove_cap\.axis: must be a direction"),
    (lambda t: t.replace("radius = 1.0\nh = 0.1", "radius = 1.8\nh = 0.1"), "built"),  # links too long
    (lambda t: t.replace("half_angle = 0.4", "half_angle = 4.0"),
     r"surfaces\.cortex\.ablate\.half_angle: must be a half-angle in \[0, pi\]"),
    (lambda t: t.replace('boundary_of = "cytoskeleton"', 'boundary_of = "membrane"'),
     r"surfaces\.cortex\.boundary_of: must name a 3-D network of the scene \(cytoskeleton\)"),
    (lambda t: t.replace('shape = "sphere"', 'shape = "cube"'), r"surfaces\.membrane\.shape: must be one of sphere"),
    (lambda t: t.replace("radius = 1.0\nh = 0.1", "semi_axes = [1.0, 1.0, 1.0]\nh = 0.1"),
     r"surfaces\.membrane\.radius: missing \(a sphere needs center, radius, h\)"),
    (lambda t: t.replace('model = "membrane-neo-hookean", mu_s = 1.0', 'model = "skalak", mu_s = 1.0'),
     r"surfaces\.membrane\.elasticity: skalak takes \{ model = \.\.\., G_s = \.\.\., C = \.\.\. \}"),
])
def test_what_cannot_work_is_refused_in_one_line(tmp_path, change, message):
    path = scene_file(tmp_path, change)
    if message == "built":  # the links' lengths are known once the structures are made
        with pytest.raises(ParameterError, match=r"links\[0\]: its ends \(membrane to cortex\) start up to 0\.9\d* "
                                                 r"apart, more than 4 spacings \(4 x 0\.1\d+\)"):
            build(load_scene(path), MPI.COMM_WORLD)
        return
    if message is None:  # the membrane's spacing is known once it is meshed
        scene = load_scene(path)
        with pytest.raises(ParameterError, match=r"surfaces\.membrane: its mean edge 0\.1\d+ is 1\.\d+ grid spacings "
                                                 r"\(fluid\.L/fluid\.N = 0\.125\), more than 1"):
            build(scene, MPI.COMM_WORLD)
        return
    with pytest.raises(ParameterError, match=message):
        load_scene(path)


def test_a_ball_boundary_surface_sits_on_the_balls_boundary_nodes_and_its_links_start_at_zero_length(tmp_path):
    built = build(load_scene(scene_file(tmp_path)), MPI.COMM_WORLD)
    ball, cortex = built.structures["cytoskeleton"], built.structures["cortex"]
    ids, x, triangles = ball.boundary_surface()
    assert isinstance(cortex, Surface) and cortex.n_global == len(ids)
    assert np.allclose(np.linalg.norm(x - 2.0, axis=1), 0.9, atol=0.02)  # gmsh's ball: nodes on its sphere
    assert cortex.enclosed_volume() == pytest.approx(meshes.enclosed_volume(x, meshes.orient_surface(triangles, x,
                                                                                                       "")))
    to_ball = built.links[1]
    assert to_ball.n_links == len(ids) and np.abs(to_ball.lengths()).max() == 0.0


def test_links_in_3d_balance_follow_eq53_and_their_cap_is_the_cone(tmp_path):
    built = build(load_scene(scene_file(tmp_path)), MPI.COMM_WORLD)
    membrane, cortex = built.structures["membrane"], built.structures["cortex"]
    links = built.links[0]
    s = membrane.comm.bcast(membrane.gather(membrane.s))
    r = s - 2.0
    angle = np.arccos(np.clip(r[:, 2] / np.linalg.norm(r, axis=1), -1, 1))
    assert links.n_links == int(np.sum(angle > 0.5)) and links.n_links < len(s)  # the cone of half-angle 0.5 cut
    cut_area = 2 * math.pi * 1.0 * (1 - math.cos(0.5))  # the cap's area on the unit sphere
    assert (len(s) - links.n_links) / len(s) == pytest.approx(cut_area / (4 * math.pi), rel=0.1)
    membrane.q_local[:] = 0.05 * np.sin(3 * membrane.s_local)  # move both sides
    cortex.q_local[:] = -0.03 * np.cos(2 * cortex.s_local)
    F = links.compute()
    assert np.abs(F[membrane].sum(0) + F[cortex].sum(0)).max() < 1e-12 * np.abs(F[membrane]).max()  # eq. 60
    # eq. 53 on one rank (this test's): each membrane node outside the cap to its nearest cortex node
    from scipy.spatial import cKDTree

    kept = np.flatnonzero(angle > 0.5)
    order = np.argsort(membrane.global_ids)  # input node numbers -> local nodes
    local = order[kept]
    nearest = cKDTree(cortex.s[np.argsort(cortex.global_ids)]).query(s[kept])[1]
    other = np.argsort(cortex.global_ids)[nearest]
    expect = 50.0 * membrane.dA[local, None] * (cortex.X[other] - membrane.X[local])
    assert np.allclose(F[membrane][local], expect, rtol=1e-13, atol=0)
    assert np.all(F[membrane][np.setdiff1d(np.arange(membrane.n_owned), local)] == 0)  # the cut links pull not
    assert links.energy() == pytest.approx(0.5 * float(np.sum(expect * (cortex.X[other] - membrane.X[local]))),
                                           rel=1e-12)


SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from mpi4py import MPI
    from fem_poroib.scene import build, load_scene
    built = build(load_scene(sys.argv[1]), MPI.COMM_WORLD)
    out = {}
    for name in ("membrane", "cortex", "cytoskeleton"):
        s = built.structures[name]
        s.set_displacement(lambda x: 0.02 * np.sin(np.array([3.0, 5.0, 7.0]) * x))
    for i, links in enumerate(built.links):
        F = links.compute()
        for struct, f in F.items():
            full = struct.gather(f)
            if MPI.COMM_WORLD.rank == 0:
                out[f"{i}:{struct.name}"] = full.tolist()
        E = links.energy()
        if MPI.COMM_WORLD.rank == 0:
            out[f"{i}:energy"] = E
    if MPI.COMM_WORLD.rank == 0:
        open(sys.argv[2], "w").write(json.dumps(out))
""")


def test_two_ranks_give_the_link_forces_of_one(tmp_path):
    script = tmp_path / "links.py"
    script.write_text(SCRIPT)
    path = scene_file(tmp_path)
    results = []
    for nproc in (1, 2):
        out = tmp_path / f"{nproc}.json"
        r = launch([script, path, out], nproc=nproc, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        results.append(json.loads(out.read_text()))
    one, two = results
    assert sorted(one) == sorted(two) and len(one) == 6
    for key in one:  # the links' arithmetic is the same on every rank; the lumped areas dA (their weights)
        a, b = np.array(one[key]), np.array(two[key])  # are sums over cells in the partition's order
        assert np.abs(a - b).max() <= 1e-14 * np.abs(a).max(), key
    assert np.abs(np.array(one["0:membrane"])).max() > 0


def test_a_3d_scene_runs_and_its_summary_gives_each_surfaces_area_and_volume(tmp_path):
    path = scene_file(tmp_path)
    r = launch(["-m", "fem_poroib.cli", "run", path, "--output", tmp_path / "run"], timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    membrane = summary["surfaces"]["membrane"]
    assert membrane["area_reference"] == pytest.approx(4 * math.pi, rel=0.01)
    assert membrane["volume_reference"] == pytest.approx(4 / 3 * math.pi, rel=0.02)
    assert abs(membrane["volume"] / membrane["volume_reference"] - 1) < 1e-5  # 10 steps: no leak to speak of
    assert "surface membrane: area" in r.stdout and "fluid: 32^3 periodic grid" in r.stdout


def test_an_ablated_cap_carries_no_tension_and_is_the_cones(tmp_path):
    built = build(load_scene(scene_file(tmp_path)), MPI.COMM_WORLD)
    cortex = built.structures["cortex"]
    (tension,) = [f for f in built.system.forces if getattr(f, "acts_on", None) is cortex]
    cap = cortex.cells_in_cap(cortex.center_ref, [0.0, 0.0, 1.0], 0.4)
    assert np.array_equal(tension.cells, ~cap) and tension.force_path == "compiled"
    n_cells = len(cortex.cells)
    assert cap[:n_cells].sum() / n_cells == pytest.approx((1 - math.cos(0.4)) / 2, rel=0.15)  # the cone's area
    F = tension.compute()
    inside = np.setdiff1d(np.unique(cortex.cells[cap[:n_cells]]), cortex.cells[~cap[:n_cells]])  # only cap cells
    assert inside.size > 0 and np.all(F[inside[inside < cortex.n_owned]] == 0)
    assert np.abs(F).max() > 0


@pytest.mark.parametrize("nproc", [1, 2])
def test_a_surface_from_a_file_outside_the_box_is_refused_when_built(tmp_path, nproc):
    import meshio

    from fem_poroib import compat

    msh = meshes.sphere_surface(MPI.COMM_SELF, R=1.0, center=(3.6, 2.0, 2.0), h=0.1)
    meshio.write(tmp_path / "shifted.vtu", meshio.Mesh(msh.geometry.x, [("triangle", compat.geometry_dofmap(msh))]))
    path = scene_file(tmp_path, lambda t: t.replace('shape = "sphere"\ncenter = [2.0, 2.0, 2.0]\nradius = 1.0\nh = 0.1',
                                                    'shape = "file"\nmesh = "shifted.vtu"'))
    r = launch(["-m", "fem_poroib.cli", "check", path, "--build"], nproc=nproc, timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("fem-poroib: error")]
    assert len(lines) == 1, r.stderr[-2000:]  # the span's digits are gmsh's nodes': x from 2.6 to 4.6
    assert re.search(r"surfaces\.membrane\.mesh: it spans \[2\.60?\d*, 4\.6\] x .* outside the periodic box "
                     r"\[0, 4\]\^3 \(fluid\.L\); move it inside \(got .*shifted\.vtu.\)$", lines[0]), lines[0]


def test_a_copied_surface_sits_under_its_original_node_for_node():
    scene = load_scene(ROOT / "demos" / "bleb3d_viscous_detachment.toml", [("fluid.N", "24"),
                                                                          ("surfaces.membrane.h", "1.1")])
    built = build(scene, MPI.COMM_WORLD)
    membrane, cortex = built.structures["membrane"], built.structures["cortex"]
    X, Y = membrane.triangles()[0], cortex.triangles()[0]
    c = np.full(3, 15.0)
    assert cortex.n_global == membrane.n_global and np.allclose(Y - c, 0.999 * (X - c), rtol=0, atol=1e-12)
    lengths = built.links[0].lengths()
    assert np.allclose(lengths, 0.01, rtol=1e-9)  # along the radius, 10 µm × 0.001
    cut = len(X) - built.links[0].n_links
    assert cut == int(np.sum(np.arccos(np.clip((X - c)[:, 0] / np.linalg.norm(X - c, axis=1), -1, 1)) <= 0.21598449493429827))
