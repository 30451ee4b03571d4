"""Scenes: TOML round trip, refusal of bad scenes with key and line, building only what is listed."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from helpers import launch
from mpi4py import MPI

from fem_poroib.errors import ParameterError
from fem_poroib.stepping import Simulation
from fem_poroib.scene import NetworkSpec, build, describe, dump_scene, load_scene

ROOT = Path(__file__).resolve().parent.parent
DEMOS = ROOT / "demos"

DRAGGED = """name = "a dragged ring"
[curves.ring]
center = [0.5, 0.5]
radius = 0.25
points = 64
motion = 2.0
tension = { gamma = 0.0, k = 1.0 }
[time]
t_end = 0.01
"""


@pytest.mark.parametrize("name", ["bleb_viscous_literal.toml", "bleb_poroelastic_literal.toml", "bleb_viscous_per_point.toml",
                                  "bleb_poroelastic_per_point.toml", "crawl_poroelastic.toml",
                                  "crawl_elastic.toml"])
def test_round_trip(tmp_path, name):
    scene = load_scene(DEMOS / name)
    path = tmp_path / "again.toml"
    path.write_text(dump_scene(scene))
    assert load_scene(path) == scene


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("radius = 10.0", "radius = -10.0"), r"curves\.membrane\.radius: must be a finite number > 0 \(line 24\)"),
        (lambda t: t.replace("points = 267\nmotion = \"fluid\"", "points = 267\nmotion = \"fluid\"\ncolour = 3", 1),
         r"curves\.membrane\.colour: unknown key \(line 27\)"),
        (lambda t: t.replace('b = "membrane"', 'b = "membrne"'), r"links\[0\]\.b: must name a structure .* \(line 38\)"),
        (lambda t: t.replace("mu = 1.0 ", "mu = 0.0 "), r"fluid\.mu: must be a finite number > 0 \(line 20\)"),
        (lambda t: t.replace("t_end = 20.0\n", ""), r"time\.t_end: missing"),
        (lambda t: t.replace("[fluid]", "[fluids]"), r"fluids: unknown key"),
        (lambda t: t.replace('motion = "fluid"', 'motion = "water"'), r"curves\.membrane\.motion: must be \"fluid\" or a drag"),
        (lambda t: re.sub(r"\[fluid\]\n(.*\n){3}", "fluid = 3\n", t), r"fluid: must be a table"),
        (lambda t: t.replace("[[links]]", "[links.first]"), r"links: must be an array of tables"),
    ],
)
def test_bad_scenes_name_key_and_line(tmp_path, edit, message):
    text = (DEMOS / "bleb_viscous_literal.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(edit(text))
    with pytest.raises(ParameterError, match=message):
        load_scene(path)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace('network = "cytoskeleton"', 'network = "cortex"'),
         r"adhesions\.adhesion\.network: must name a network of the scene \(cytoskeleton\) \(line 42\)"),
        (lambda t: t.replace('boundary_of = "cytoskeleton"', 'boundary_of = "net"'),
         r"curves\.membrane\.boundary_of: must name a network .* \(line 31\)"),
        (lambda t: t.replace("length = 300.0", "radius = 50.0"), r"networks\.cytoskeleton\.length: missing"),
        (lambda t: t.replace('shape = "capsule"', 'shape = "ellipse"'),
         r"networks\.cytoskeleton\.shape: must be one of disk, capsule, ball \(line 17\)"),
        (lambda t: t.replace("epsilon = 1.5625e-5", "epsilon = 0.0"),
         r"adhesions\.adhesion\.epsilon: must be a finite number > 0 \(line 45\)"),
        (lambda t: t.replace('update = "exact"', "").replace("period = 100.0\n\n[time]", 'period = 100.0\nupdate = "rk4"\n\n[time]'),
         r"adhesions\.adhesion\.update: must be one of exact, explicit"),
        (lambda t: t.replace("wavelength = 1200.0, period", "period"), r"networks\.cytoskeleton\.active: must be \{ A ="),
        (lambda t: t.replace('integrator = "rkc2"', 'integrator = "rk4"'),
         r"time\.integrator: must be one of explicit-euler, heun, rkc2, rkc2-split, backward-euler, sdirk2"),
        (lambda t: t.replace("rtol = 4e-4", "initial_layer = -1.0"),
         r"time\.initial_layer: must be a finite number >= 0"),
        (lambda t: t.replace("rtol = 4e-4", "rtol = 4e-4\ninitial_layer = 0.05"),
         r"time\.initial_layer: with time\.rtol the error controller resolves the initial layer"),
    ],
)
def test_bad_crawl_scenes(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(edit((DEMOS / "crawl_poroelastic.toml").read_text()))
    with pytest.raises(ParameterError, match=message):
        load_scene(path)


def test_mesh_symmetry_is_a_capsules(tmp_path):
    """mesh_symmetry: "none" or "mirror", and a mirror-symmetric mesh is a capsule's only."""
    text = (DEMOS / "crawl_elastic.toml").read_text()
    for edit, message in (('mesh_symmetry = "axis"', r'networks\.cytoskeleton\.mesh_symmetry: must be one of none, '
                           r"mirror \(line \d+\)"), ("mesh_symmetry = 1", "must be one of none, mirror")):
        path = tmp_path / "bad.toml"
        path.write_text(re.sub(r"mesh_symmetry = .*|(?=model = )", edit + "\n", text, count=1))
        with pytest.raises(ParameterError, match=message):
            load_scene(path)
    disk = dict(name="n", center=(5.0, 5.0), model="spring", mu_E=1.0, lambda_E=1.0, drag=1.0, radius=1.0,
                boundary_points=16)
    assert NetworkSpec(**disk).mesh_symmetry == "none"
    with pytest.raises(ParameterError, match="networks.n.mesh_symmetry: mirror is a capsule's mesh"):
        NetworkSpec(**disk, mesh_symmetry="mirror")


def test_invalid_toml_and_missing_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = [\n")
    with pytest.raises(ParameterError, match="scene: not valid TOML"):
        load_scene(path)
    with pytest.raises(ParameterError, match="scene: cannot read"):
        load_scene(tmp_path / "none.toml")


def test_scene_without_fluid_builds_and_calls_no_stokes(tmp_path, monkeypatch):
    import fem_poroib.fluid as fluid

    def refuse(*args, **kwargs):
        raise AssertionError("a scene without fluid built a Stokes solver")

    monkeypatch.setattr(fluid.StokesFFT, "__init__", refuse)
    monkeypatch.setattr(fluid.StokesFFT, "solve", refuse)
    path = tmp_path / "ring.toml"
    path.write_text(DRAGGED)
    built = build(load_scene(path), MPI.COMM_WORLD)
    assert built.system.fluid is None
    ring = built.structures["ring"]
    ring.X[:] = 0.5 + 1.05 * (ring.s - 0.5)
    sim = Simulation(built.system, dt=5e-4)
    sim.advance(40)
    r = np.linalg.norm(ring.X - 0.5, axis=1)
    assert r.max() < 1.05 * 0.25  # it contracts towards its rest length


def test_a_fluid_free_scene_needs_drag(tmp_path):
    path = tmp_path / "ring.toml"
    path.write_text(DRAGGED.replace("motion = 2.0", 'motion = "fluid"'))
    with pytest.raises(ParameterError, match="curves.ring.motion: a scene without fluid needs a drag"):
        load_scene(path)


def cli(*args, nproc=1):
    return launch(["-m", "fem_poroib.cli", *args], nproc, timeout=300)


def test_cli_check_and_run_restart_identity(tmp_path):
    r = cli("check", str(DEMOS / "bleb_viscous_literal.toml"), "--build")
    assert r.returncode == 0 and "no fluid" not in r.stdout and "curve membrane: 267 points" in r.stdout
    straight, half, rest = tmp_path / "s.npz", tmp_path / "h.npz", tmp_path / "r.npz"
    scene = str(DEMOS / "bleb_viscous_literal.toml")
    assert cli("run", scene, "--t-end", "0.02", "--checkpoint", str(straight)).returncode == 0
    assert cli("run", scene, "--t-end", "0.01", "--checkpoint", str(half)).returncode == 0
    r = cli("run", scene, "--t-end", "0.02", "--restart", str(half), "--checkpoint", str(rest))
    assert r.returncode == 0, r.stderr
    a, b = np.load(straight), np.load(rest)
    assert int(a["steps"]) == int(b["steps"]) == 400
    for key in ("membrane__X", "cortex__X"):
        assert np.array_equal(a[key], b[key])


def test_cli_bad_scene_is_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text((DEMOS / "bleb_viscous_literal.toml").read_text().replace("points = 267", "points = 2", 1))
    r = cli("check", str(path))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "curves.membrane.points" in r.stderr and "line 25" in r.stderr


def test_poroelastic_scene_restart_under_mpi(tmp_path):
    """Network, curves and links in 2 ranks: a restarted run matches an uninterrupted one."""
    scene = str(DEMOS / "bleb_poroelastic_literal.toml")
    straight, half, rest = tmp_path / "s.npz", tmp_path / "h.npz", tmp_path / "r.npz"
    common = ["--set", "time.dt=4e-5", "--set", "time.rtol=none", "--progress", "0"]  # fixed steps
    assert cli("run", scene, "--t-end", "0.004", "--checkpoint", str(straight), *common, nproc=2).returncode == 0
    assert cli("run", scene, "--t-end", "0.002", "--checkpoint", str(half), *common, nproc=2).returncode == 0
    r = cli("run", scene, "--t-end", "0.004", "--restart", str(half), "--checkpoint", str(rest), *common, nproc=2)
    assert r.returncode == 0, r.stderr
    a, b = np.load(straight), np.load(rest)
    assert int(a["steps"]) == int(b["steps"]) == 100
    # bit for bit: the partition is the same in every launch (one Scotch thread, fem_poroib.meshes)
    keys = [k for k in a.files if k.endswith("q")]
    assert keys
    for key in ["membrane__X", "cortex__X", *keys]:
        assert np.abs(a[key]).max() > 1e-6 and np.array_equal(a[key], b[key]), key


def test_per_rank_checkpoint_of_a_crawl_restarts_on_any_rank_count(tmp_path):
    """A .ckpt folder (every rank its own file: network, adhesion points; membrane in rank 0's) written by
    2 ranks: restarted on 2 ranks it continues bit for bit, on 1 rank to rounding."""
    scene = str(DEMOS / "crawl_poroelastic.toml")
    common = ["--set", "time.rtol=none", "--set", "time.dt=2e-3", "--set", "time.initial_layer=0.05", "--set", "time.adapt_every=0.02", "--progress", "0"]
    straight, ck = tmp_path / "s.npz", tmp_path / "h.ckpt"
    assert cli("run", scene, "--t-end", "0.06", "--checkpoint", str(straight), *common, nproc=2).returncode == 0
    r = cli("run", scene, "--t-end", "0.04", "--checkpoint", str(ck), *common, nproc=2)
    assert r.returncode == 0, r.stderr
    (step,) = [p.name for p in ck.iterdir() if p.is_dir()]
    assert sorted(p.name for p in (ck / step).iterdir()) == ["rank00000.npz", "rank00001.npz"]
    a = np.load(straight)
    for n in (2, 1):
        rest = tmp_path / f"r{n}.npz"
        r = cli("run", scene, "--t-end", "0.06", "--restart", str(ck), "--checkpoint", str(rest), *common, nproc=n)
        assert r.returncode == 0, r.stderr
        b = np.load(rest)
        assert int(a["steps"]) == int(b["steps"])
        for key in ("adhesion__X", "cytoskeleton__q", "membrane__X"):
            if n == 2:
                assert np.array_equal(a[key], b[key]), key
            else:  # another partition: the sums in another order
                assert np.abs(a[key] - b[key]).max() <= 1e-10 * np.abs(a[key]).max(), key


def _run_straight_and_restarted(tmp_path, scene, common, t_end, t_half):
    """`fem-poroib run` to t_end at once, and to t_half then restarted to t_end: the three checkpoints."""
    scene = str(DEMOS / scene)
    straight, half, rest = tmp_path / "s.npz", tmp_path / "h.npz", tmp_path / "r.npz"
    assert cli("run", scene, "--t-end", t_end, "--checkpoint", str(straight), *common).returncode == 0
    assert cli("run", scene, "--t-end", t_half, "--checkpoint", str(half), *common).returncode == 0
    r = cli("run", scene, "--t-end", t_end, "--restart", str(half), "--checkpoint", str(rest), *common)
    assert r.returncode == 0, r.stderr
    return np.load(straight), np.load(rest), np.load(half)


def test_crawl_scene_restart_is_bit_identical(tmp_path):
    """Adhesion points and the time-dependent waves survive a restart exactly (the clock included)."""
    a, b, h = _run_straight_and_restarted(tmp_path, "crawl_elastic.toml", ["--set", "time.dt=0.1", "--progress", "0"],
                                          "4", "2")
    assert int(a["steps"]) == int(b["steps"]) == 40
    assert "adhesion__X" in a.files and not np.array_equal(a["adhesion__X"], h["adhesion__X"])
    for key in ("adhesion__X", "cytoskeleton__q"):
        assert np.array_equal(a[key], b[key])


def test_poroelastic_crawl_restart_with_rkc2_is_bit_identical(tmp_path):
    """rkc2 through the initial layer and its re-estimated stages: a restart continues exactly."""
    a, b, _ = _run_straight_and_restarted(tmp_path, "crawl_poroelastic.toml",
                                          ["--set", "time.rtol=none", "--set", "time.dt=2e-3", "--set", "time.initial_layer=0.05", "--set", "time.adapt_every=0.02",
                                           "--progress", "0"], "0.1", "0.04")
    assert int(a["steps"]) == int(b["steps"]) == 50 and int(a["integrator__stages"]) >= 10
    for key in ("adhesion__X", "cytoskeleton__q", "membrane__X"):
        assert np.array_equal(a[key], b[key]), key


def _bleb(tmp_path, edit=lambda t: t, name="bleb_viscous_literal.toml"):
    path = tmp_path / "scene.toml"
    path.write_text(edit((DEMOS / name).read_text()))
    return path


def test_scene_files_are_utf8_with_or_without_a_byte_order_mark(tmp_path):
    text = (DEMOS / "bleb_viscous_literal.toml").read_text().replace('name = "bleb, viscous cytoplasm, Table 1 literal"', 'name = "bleb, µm"')
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert load_scene(path).name == "bleb, µm"
    path.write_bytes(text.encode("utf-16"))
    with pytest.raises(ParameterError, match=r"scene: .*bom\.toml is not (a text file|UTF-8 text)"):
        load_scene(path)


@pytest.mark.parametrize("edit, name, message", [
    (lambda t: t.replace("boundary_points = 267", "boundary_points = 2000000"), "bleb_poroelastic_literal.toml",
     r"networks\.cytoskeleton\.boundary_points: must be an integer in \[8, 1000000\] \(line 52\)"),
    (lambda t: t.replace("center = [200.0, 200.0]", "center = [200.0, 360.0]", 1), "crawl_poroelastic.toml",
     r"networks\.cytoskeleton\.center: with its length and width it spans \[50, 350\] x \[310, 410\], outside the "
     r"periodic box \[0, 400\]\^2"),
    (lambda t: t.replace("length = 300.0", "length = 500.0", 1), "crawl_poroelastic.toml",
     r"networks\.cytoskeleton\.length: it is 500 x 100, larger than the periodic box \(fluid.L = 400\)"),
    (lambda t: t.replace("h = 9.37", "h = 60.0", 1), "crawl_poroelastic.toml",
     r"networks\.cytoskeleton\.h: must be < width/2 = 50 \(line 21\)"),
])
def test_sanity_limits_name_key_and_line(tmp_path, edit, name, message):
    with pytest.raises(ParameterError, match=message):
        load_scene(_bleb(tmp_path, edit, name))


def test_memory_estimate_is_checked_against_the_machine(tmp_path, monkeypatch):
    import fem_poroib.scene as scene_module

    path = _bleb(tmp_path, lambda t: t.replace("N = 64", "N = 4096"))
    parts = scene_module.memory_estimate(load_scene(path))
    assert parts["grid"] == 4096 ** 2 * 128 and set(parts) == {"libraries", "grid", "curves"}
    monkeypatch.setattr(scene_module, "_machine_memory", lambda: 2 * 2 ** 30)
    with pytest.raises(ParameterError, match=r"^scene: a run would need about 2\.3 GB of memory \(grid 2\.0, "
                                             r"libraries 0\.3 GB\), more than 75% of this machine's 2\.0 GB"):
        load_scene(path)
    load_scene(DEMOS / "bleb_poroelastic_literal.toml")  # ~0.33 GB: fits


def test_long_links_are_refused_unless_allowed(tmp_path):
    moved = _bleb(tmp_path, lambda t: t.replace("radius = 9.99", "radius = 5.0"))
    with pytest.raises(ParameterError, match=r"links\[0\]: its ends \(cortex to membrane\) start up to 5 apart, "
                                             r"more than 4 spacings \(4 x 0\.469\).*max_initial_length = 6 "):
        build(load_scene(moved), MPI.COMM_WORLD)
    allowed = _bleb(tmp_path, lambda t: t.replace("radius = 9.99", "radius = 5.0")
                    .replace('pairing = "index"', 'pairing = "index"\nmax_initial_length = 6.0'))
    scene = load_scene(allowed)
    assert scene.links[0].max_initial_length == 6.0 and load_scene(allowed) == scene
    assert len(build(scene, MPI.COMM_WORLD).links[0].lengths()) == 249


def test_set_none_removes_a_key(tmp_path):
    """``--set KEY=none`` removes a key (its default applies); a ``--dt`` without ``--rtol`` asks a
    scene with a tolerance for fixed steps, and a ``--set`` may still give one."""
    from fem_poroib.cli import scene_changes

    scene = DEMOS / "bleb_poroelastic_per_point.toml"
    assert load_scene(scene).time.rtol == 1e-2
    fixed = load_scene(scene, scene_changes(["time.rtol=none", "time.dt=1e-3"]))
    assert fixed.time.rtol is None and fixed.time.dt == 1e-3
    assert load_scene(scene, scene_changes([], dt=1e-3)).time.rtol is None
    assert load_scene(scene, scene_changes(["time.rtol=1e-3"], dt=1e-3)).time.rtol == 1e-3
    assert load_scene(scene, scene_changes([], rtol=1e-4, dt=1e-3)).time.rtol == 1e-4


@pytest.mark.parametrize("item, message", [
    ("time.rtoll=none", "time.rtoll: unknown key (--set time.rtoll=none); allowed: adapt_every, atol, dense_output, dt, "
                        "initial_layer, integrator, rtol, t_end"),
    ("curves.membrane.radiuss=none", "curves.membrane.radiuss: unknown key (--set curves.membrane.radiuss=none); "
                                     "allowed: boundary_of, center, motion, points, radius, tension"),
    ("links.0.kk=none", "links.0.kk: unknown key (--set links.0.kk=none); allowed: a, b, cut_edge, k, "
                        "max_initial_length, pairing, remove_cap, remove_sector"),
    ("flud=none", "flud: unknown key (--set flud=none); allowed: adhesions, curves, fluid, links, name, networks, "
                  "surfaces, time"),
    ("curves.membrame=none", "set: curves.membrame: the scene has no 'membrame' here (got 'none')"),
    ("curves.membrane.tension.kk=none", "set: curves.membrane.tension.kk: the scene has no 'kk' here (got 'none')"),
])
def test_set_none_of_an_unknown_key_is_refused(item, message):
    """``time.rtoll=none`` (a misspelt key) was accepted and changed nothing; a key of the table that the
    file leaves out (``time.atol=none``) still is."""
    from fem_poroib.cli import scene_overrides

    scene = DEMOS / "bleb_viscous_per_point.toml"
    with pytest.raises(ParameterError) as info:
        load_scene(scene, scene_overrides([item]))
    assert str(info.value) == message
    assert load_scene(scene, scene_overrides(["time.atol=none", "fluid.shear_speed=none"])) == load_scene(scene)


@pytest.mark.parametrize("nproc", [1, 2])
def test_set_none_of_an_unknown_key_is_one_line(nproc):
    out = launch(["-m", "fem_poroib.cli", "check", DEMOS / "bleb_viscous_per_point.toml", "--set", "time.rtoll=none"],
                 nproc=nproc, timeout=120)
    lines = [ln for ln in out.stderr.splitlines() if "error" in ln]
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert lines[0] == ("fem-poroib: error: time.rtoll: unknown key (--set time.rtoll=none); allowed: adapt_every, "
                        "atol, dense_output, dt, initial_layer, integrator, rtol, t_end") and "is valid" not in out.stdout


SHEARED = """name = "a ring in a shear flow"
[fluid]
N = 32
L = 2.0
mu = 0.5
shear_speed = 0.3
[curves.ring]
center = [1.0, 1.0]
radius = 0.25
points = 64
motion = "fluid"
[time]
t_end = 0.01
"""


@pytest.mark.parametrize("speed", [0.3, -0.7])
def test_shear_speed_drives_the_periodic_shear_flow(tmp_path, speed):
    """fluid.shear_speed = U₀: the body force μU₀(2π/L)² sin(2πy/L) x̂ and its steady Stokes flow U₀ sin(2πy/L) x̂
    (one Fourier mode: exact to rounding), which the ring's points follow."""
    path = tmp_path / "sheared.toml"
    path.write_text(SHEARED.replace("shear_speed = 0.3", f"shear_speed = {speed}"))
    built = build(load_scene(path), MPI.COMM_WORLD)
    fluid = built.system.fluid
    _, y = fluid.grid.coordinates(mesh=True)
    k = 2 * np.pi / 2.0
    assert np.allclose(fluid.body_force[0], 0.5 * speed * k**2 * np.sin(k * y), rtol=0, atol=1e-14)
    assert np.all(fluid.body_force[1] == 0)
    u, _ = built.system.pressure()  # the ring exerts no force: the flow is the background's alone
    assert np.allclose(u[0], speed * np.sin(k * y), rtol=0, atol=1e-12 * abs(speed))
    assert np.allclose(u[1], 0, rtol=0, atol=1e-12 * abs(speed))
    ring = built.structures["ring"]
    sim = Simulation(built.system, dt=1e-3)
    sim.advance(1)
    drift = (ring.X - ring.s)[:, 0] / 1e-3
    assert np.allclose(drift, speed * np.sin(k * ring.s[:, 1]), rtol=0, atol=0.02 * abs(speed))  # S* smooths
    assert any("background shear flow" in line for line in describe(built))


def test_no_shear_speed_is_a_fluid_at_rest(tmp_path):
    path = tmp_path / "still.toml"
    path.write_text(SHEARED.replace("shear_speed = 0.3\n", ""))
    built = build(load_scene(path), MPI.COMM_WORLD)
    assert built.scene.fluid.shear_speed == 0.0 and built.system.fluid.body_force is None


@pytest.mark.parametrize("value", ["nan", "inf", '"fast"', "[1.0]"])
def test_bad_shear_speed_names_key_and_line(tmp_path, value):
    path = tmp_path / "bad.toml"
    path.write_text(SHEARED.replace("shear_speed = 0.3", f"shear_speed = {value}"))
    with pytest.raises(ParameterError, match=r"fluid\.shear_speed: must be a finite number .*\(line 6\)"):
        load_scene(path)


def test_shear_force_in_three_dimensions():
    """The same background flow on a 3-D grid (the ball demo's): force and steady flow against the formula."""
    from fem_poroib.fluid import FluidCoupling

    fluid = FluidCoupling.build(16, mu=2.0, L=3.0, dim=3)
    f = fluid.shear_force(0.4)
    _, y, _ = fluid.grid.coordinates(mesh=True)
    k = 2 * np.pi / 3.0
    assert f.shape == fluid.grid.vector_shape
    assert np.allclose(f[0], 2.0 * 0.4 * k**2 * np.sin(k * y), rtol=0, atol=1e-14) and not f[1:].any()
    u = fluid.stokes.solve(f)
    assert np.allclose(u[0], 0.4 * np.sin(k * y), rtol=0, atol=1e-12) and np.allclose(u[1:], 0, atol=1e-12)


TWO_CELLS = """name = "two cells"
[fluid]
N = 32
L = 30.0
mu = 1.0
[networks.a]
center = [12.0, 15.0]
radius = 4.0
boundary_points = 40
model = "linear"
mu_E = 1000.0
lambda_E = 1000.0
drag = 10.0
[networks.b]
shape = "capsule"
center = [XB, 15.0]
length = 10.0
width = 4.0
h = 1.0
model = "linear"
mu_E = 1000.0
lambda_E = 1000.0
drag = 10.0
[time]
t_end = 1.0
"""


@pytest.mark.parametrize("xb, expected", [(17.0, "warning: networks a and b overlap by 4"),
                                          (21.0, "warning: networks a and b overlap (they touch)"), (21.5, None)])
def test_check_warns_about_overlapping_networks(tmp_path, xb, expected):
    """A disk of radius 4 at x = 12 and a capsule 10 x 4 (its axis from xb - 3 to xb + 3, radius 2)."""
    path = tmp_path / "two.toml"
    path.write_text(TWO_CELLS.replace("XB", repr(xb)))
    r = cli("check", str(path))
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stdout.splitlines() if line.startswith("warning:")]
    assert warnings == ([] if expected is None else [expected + ": each is meshed and moved as if the other were not "
                                                                 "there"])


def test_describe_says_which_structures_each_link_set_joins():
    built = build(load_scene(DEMOS / "bleb_viscous_per_point.toml"), MPI.COMM_WORLD)
    assert "force Links: 249 links joining cortex to membrane, k = 2502.5" in describe(built)


def test_a_bad_set_value_is_blamed_on_the_command_line():
    with pytest.raises(ParameterError) as info:
        load_scene(DEMOS / "bleb_viscous_per_point.toml", [("time.integrator", '"rk4"')])
    assert "(--set time.integrator=\"rk4\")" in str(info.value) and "line" not in str(info.value)


@pytest.mark.parametrize("points", [267, 534, 1068, 400, 2136])
def test_an_arc_cut_is_the_sector_at_any_point_count(points):
    """links.cut_edge = "arc": the cut's share of the circle is the sector's, whatever the point count
    (the points' cut is 0.981 of it at 267 points and 1.008 at 534); the links left are the scene's."""
    sector = 11 * np.pi / 160
    built = build(load_scene(DEMOS / "bleb_viscous_per_point.toml", [
        ("curves.membrane.points", str(points)), ("curves.cortex.points", str(points)),
        ("links.0.cut_edge", '"arc"')]), MPI.COMM_WORLD)
    w = built.links[0].weights
    assert math.isclose((points - w.sum()) * 2 * np.pi / points, 2 * sector, rel_tol=1e-12)
    assert np.sum(w < 1) == 2 and np.all(w > 0)  # a partial link at each edge, the rest whole
    by_points = build(load_scene(DEMOS / "bleb_viscous_per_point.toml", [
        ("curves.membrane.points", str(points)), ("curves.cortex.points", str(points))]), MPI.COMM_WORLD)
    assert abs(by_points.links[0].n_links - built.links[0].n_links) <= 2  # an edge point more or fewer each side


def test_the_arc_cut_of_any_curve_and_sector():
    """The shares cut add up to the sector's angle on an uneven curve, either way round, and for a
    sector across θ = ±π; the link force with weights is still the energy's derivative."""
    from fem_poroib.forces import Links
    from fem_poroib.scene import arc_inside
    from fem_poroib.structures import Curve

    rng = np.random.default_rng(3)
    theta = np.sort(rng.uniform(-np.pi, np.pi, 97))
    arc = 0.5 * (np.diff(np.r_[theta[-1] - 2 * np.pi, theta]) + np.diff(np.r_[theta, theta[0] + 2 * np.pi]))
    for half in (0.3, 1.2, 2.9, np.pi):
        for order in (slice(None), slice(None, None, -1)):
            cut = arc_inside(theta[order], half) * arc[order]
            assert math.isclose(cut.sum(), 2 * half, rel_tol=1e-12), (half, order)
    a = Curve.circle([2.0, 2.0], 1.0, 12)
    b = Curve.circle([2.0, 2.0], 0.9, 12)
    b.X = b.X + rng.normal(scale=0.05, size=b.X.shape)
    w = rng.uniform(0.1, 1.0, 12)
    links = Links(a, np.arange(12), b, np.arange(12), 7.0, weights=w)
    F = links.compute()[b].copy()
    X, h = b.X.copy(), 1e-6
    for j in (0, 5):
        b.X = X.copy(); b.X[j, 0] += h
        up = links.energy()
        b.X = X.copy(); b.X[j, 0] -= h
        down = links.energy()
        assert math.isclose(F[j, 0], -(up - down) / (2 * h), rel_tol=1e-6)
    b.X = X
    with pytest.raises(ParameterError, match=r"^weights: must be one factor in \[0, 1\] of k per link"):
        Links(a, np.arange(12), b, np.arange(12), 7.0, weights=np.full(12, 1.5))


def test_an_arc_cut_needs_a_curve():
    with pytest.raises(ParameterError, match=r'^links.cut_edge: "arc" needs a curve as a'):
        build(load_scene(ROOT / "docs" / "tutorials" / "capsule_cell.toml", [
            ("links.1.a", '"cytoskeleton"'), ("links.1.b", '"cortex"'), ("links.1.remove_sector", "0.5"),
            ("links.1.cut_edge", '"arc"')]), MPI.COMM_WORLD)
    with pytest.raises(ParameterError, match=r'^links.cut_edge: must be "points" or "arc"'):
        load_scene(DEMOS / "bleb_viscous_per_point.toml", [("links.0.cut_edge", '"angle"')])
