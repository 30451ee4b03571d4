"""`fem-poroib plot`: a run drawn from its folder alone, as a PNG and as a movie (MP4 by ffmpeg, GIF by pillow),
a 3-D run in a plane (its network cut through it), a run in progress; bad input as one line naming the option."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY_CELL, finish, launch, launch_each

from fem_poroib.io.runs import load_run
from fem_poroib.plot import Plane, polygon_areas, tetrahedra_section

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def plot(*args, env=None):
    return subprocess.run([sys.executable, "-m", "fem_poroib.cli", "plot", *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=ROOT, env=env or ENV)


def drawn(path):
    """True if the PNG at ``path`` holds a picture: many colours, not one background."""
    import matplotlib.image as mpimg

    pixels = mpimg.imread(path)[..., :3].reshape(-1, 3)
    return len(np.unique(np.round(pixels * 255), axis=0)) > 100 and pixels.std() > 0.05


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A tiny 2-D cell (21 snapshots: a network, a curve, a fluid) and the 3-D radial ball (3 snapshots)."""
    out = tmp_path_factory.mktemp("plot")
    scene = out / "tiny.toml"
    scene.write_text(TINY_CELL)
    for args in (["-m", "fem_poroib.cli", "run", scene, "--output", out / "cell", "--progress", 0],
                 [ROOT / "demos" / "radial_relaxation.py", "--dim", 3, "--N", 16, "--t-end", 0.02, "--output",
                  out / "ball"]):
        r = launch(args, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
    return out


def test_a_png_of_the_first_middle_and_last_snapshots(runs):
    r = plot(runs / "cell", "--png", runs / "cell.png")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.splitlines() == [f"wrote {runs / 'cell.png'} (pressure at t = 0, 0.0025, 0.005)"]
    assert drawn(runs / "cell.png")
    r = plot(runs / "cell", "--field", "speed", "--times", "0.001", "0.004")  # nearest snapshots, into the folder
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"wrote {runs / 'cell' / 'plot.png'} (speed at t = 0.001, 0.004)"
    assert drawn(runs / "cell" / "plot.png")


@pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
                    reason="ffmpeg is not installed (apt-get install ffmpeg, or make paraview): the GIF tests run")
def test_an_mp4_has_a_frame_per_snapshot(runs):
    movie = runs / "cell.mp4"
    r = plot(runs / "cell", "--movie", movie)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.strip() == f"wrote {movie} (21 frames, 10 per second, H.264 by ffmpeg)"
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                            "stream=codec_name,nb_read_frames", "-of", "csv=p=0", str(movie)],
                           capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0 and probe.stdout.strip() == "h264,21", probe.stdout + probe.stderr
    assert not list(runs.glob(".*.tmp*"))


def test_a_gif_by_pillow_and_without_ffmpeg_an_mp4_becomes_one(runs, tmp_path):
    from PIL import Image

    r = plot(runs / "cell", "--movie", tmp_path / "a.gif", "--fps", 5)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.strip() == f"wrote {tmp_path / 'a.gif'} (21 frames, 5 per second, a GIF by pillow)"
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 21
    (tmp_path / "mpl").mkdir()  # matplotlib told that ffmpeg is nowhere
    (tmp_path / "mpl" / "matplotlibrc").write_text(f"animation.ffmpeg_path: {tmp_path / 'no' / 'ffmpeg'}\n")
    no_ffmpeg = dict(ENV, MPLCONFIGDIR=str(tmp_path / "mpl"))
    r = plot(runs / "cell", "--movie", tmp_path / "b.mp4", "--png", tmp_path / "b.png", env=no_ffmpeg)
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.splitlines()) == 1 and "ffmpeg is not installed" in r.stdout
    assert f"{tmp_path / 'b.gif'} (21 frames" in r.stdout and f"{tmp_path / 'b.png'} (pressure" in r.stdout
    assert not (tmp_path / "b.mp4").exists() and drawn(tmp_path / "b.png")
    with Image.open(tmp_path / "b.gif") as gif:
        assert gif.n_frames == 21


def test_a_3d_run_in_a_plane(runs, tmp_path):
    r = plot(runs / "ball", "--slice", "y=0.5", "--field", "velocity_z", "--png", tmp_path / "ball.png")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"wrote {tmp_path / 'ball.png'} (velocity_z at t = 0, 0.01, 0.02)"
    assert drawn(tmp_path / "ball.png")
    r = plot(runs / "ball", "--slice", "x=0.4", "--field", "none", "--times", "0.02", "--png", tmp_path / "cut.png")
    assert r.returncode == 0 and r.stdout.strip() == f"wrote {tmp_path / 'cut.png'} (the structures at t = 0.02)"
    # the network's cut through the ball's centre: a disk of its radius (0.3), to the mesh's resolution
    net = load_run(runs / "ball").structures["network"]
    for axis in range(3):
        area = polygon_areas(tetrahedra_section(net.reference(), net.cells, Plane(axis, 0.5))).sum()
        assert abs(area / (np.pi * 0.3**2) - 1) < 0.03, (axis, area)


def test_the_cut_of_one_tetrahedron():
    corner = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    tri = tetrahedra_section(corner, np.array([[0, 1, 2, 3]]), Plane(2, 0.5))  # (0, 0), (0.5, 0), (0, 0.5)
    assert len(tri) == 1 and len(tri[0]) == 3 and np.isclose(polygon_areas(tri)[0], 0.125)
    across = np.array([[0.0, 0, 0], [1, 1, 0], [1, 0, 1], [0, 1, 1]])  # two corners below z = 0.5, two above
    quad = tetrahedra_section(across, np.array([[0, 1, 2, 3]]), Plane(2, 0.5))  # (0.5, 0), (1, 0.5), (0.5, 1), (0, 0.5)
    assert len(quad[0]) == 4 and np.isclose(polygon_areas(quad)[0], 0.5)  # its corners in turn around it
    assert tetrahedra_section(corner, np.array([[0, 1, 2, 3]]), Plane(2, 2.0)) == []


def test_a_run_in_progress_is_drawn_up_to_its_latest_snapshot(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_CELL)
    pv = tmp_path / "pv"
    cmd = [sys.executable, "-m", "fem_poroib.cli", "run", scene, "--output", pv, "--t-end", 1000, "--sample", 0.0025,
           "--progress", 0]
    p = subprocess.Popen(list(map(str, cmd)), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env=ENV, start_new_session=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and p.poll() is None and not list(pv.glob("unfinished-*/fluid.pvd")):
            time.sleep(0.2)
        time.sleep(1.0)
        r = plot(pv, "--png", tmp_path / "now.png")
        assert r.returncode == 0, r.stderr
        assert "a run in progress, read from " + str(pv / "unfinished-") in r.stdout and drawn(tmp_path / "now.png")
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
        finish(p, timeout=60)


BAD_PLOTS = [
    (["nowhere"], "run: nowhere does not exist; give the --output folder of a run"),
    (["{cell}", "--field", "vorticity"],
     "field: this run has no field 'vorticity'; it has pressure, speed, velocity_x, velocity_y, none"),
    (["{cell}", "--times", "0", "7"], "times: must lie within the run's snapshots, t = 0 to 0.005 (21 snapshots) "
                                      "(got 7.0)"),
    (["{cell}", "--slice", "z=0.5"], "slice: only a 3-D run is drawn in a plane; this run is 2-D (got 'z=0.5')"),
    (["{cell}", "--movie", "cell.avi"], "movie: must end in .mp4 (ffmpeg) or .gif (pillow) (got 'cell.avi')"),
    (["{cell}", "--fps", "0", "--movie", "cell.gif"], "fps: must be a number of frames per second > 0 (got 0.0)"),
    (["{ball}", "--slice", "w=0.5"], "slice: must be AXIS=VALUE, AXIS x, y or z, VALUE in the box [0, 1] (got 'w=0.5')"),
    (["{ball}", "--slice", "z=3"], "slice: must be AXIS=VALUE, AXIS x, y or z, VALUE in the box [0, 1] (got 'z=3')"),
    (["{cell}", "--times", "soon"], "fem-poroib plot: error: argument --times: invalid float value: 'soon'"),
]


def test_bad_input_is_one_line_naming_the_option(runs):
    cases = [["plot", *(a.format(cell=runs / "cell", ball=runs / "ball") for a in args)] for args, _ in BAD_PLOTS]
    for (args, line), r in zip(BAD_PLOTS, launch_each("fem-poroib", cases)):
        assert r.returncode == 2 and r.stdout == "", (args, r.stdout + r.stderr)
        assert r.stderr.splitlines() == [line if line.startswith("fem-poroib plot") else f"fem-poroib: error: {line}"]
