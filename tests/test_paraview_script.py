"""ParaView itself opens every kind of file a run writes: docs/tutorials/paraview_view.py under pvbatch (with
ParaView's own readers: PVDReader, Xdmf3ReaderS, XMLUnstructuredGridReader, XMLImageDataReader,
XMLPartitionedImageDataReader) on a 2-D cell (a network, a curve, a fluid) and on a 3-D ball whose grid is in
pieces on 2 ranks, each rendered offscreen into a PNG that is not blank.  `make paraview` installs ParaView."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import TINY_CELL, launch

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "docs" / "tutorials" / "paraview_view.py"

pytestmark = pytest.mark.skipif(shutil.which("pvbatch") is None,
                                reason="ParaView is not installed (make paraview installs Debian's paraview and xvfb)")


def pvbatch(*args):
    """The script under pvbatch, on Xvfb's virtual screen (Debian's ParaView renders through X) unless there is
    a display.  `-noreset`: ParaView connects to the screen twice, and an Xvfb that resets when its last client
    leaves refuses the second connection now and then (vtkXOpenGLRenderWindow: "bad X server connection",
    SIGABRT; 4 of 12 starts here)."""
    cmd = ["pvbatch", str(SCRIPT), *map(str, args)]
    if not os.environ.get("DISPLAY"):
        assert shutil.which("xvfb-run"), "no display and no xvfb-run: make paraview installs xvfb"
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24 -noreset", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


def drawn(path):
    """True if the PNG holds a picture: many colours, and far from all of it the white background."""
    import matplotlib.image as mpimg

    pixels = mpimg.imread(path)[..., :3].reshape(-1, 3)
    return len(np.unique(np.round(pixels * 255), axis=0)) > 100 and np.mean(pixels.min(axis=1) < 0.9) > 0.2


def readers(stdout):
    """(file, reader) of each line the script printed for a file it opened."""
    return [tuple(line.split()[:2]) for line in stdout.splitlines() if not line.startswith("wrote ")]


def test_paraview_opens_a_2d_run_and_renders_it(tmp_path):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY_CELL)
    r = launch(["-m", "fem_poroib.cli", "run", scene, "--output", tmp_path / "cell", "--progress", 0])
    assert r.returncode == 0, r.stderr[-3000:]
    png = tmp_path / "cell.png"
    r = pvbatch(tmp_path / "cell", "--png", png)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert readers(r.stdout) == [("cell.pvd", "PVDReader"), ("cell_0000.vtu", "XMLUnstructuredGridReader"),
                                 ("fluid.pvd", "PVDReader"), ("fluid_0000.vti", "XMLImageDataReader"),
                                 ("membrane.pvd", "PVDReader"), ("membrane_0000.vtu", "XMLUnstructuredGridReader"),
                                 ("cell.xdmf", "Xdmf3ReaderS")]
    assert "21 times" in r.stdout and r.stdout.splitlines()[-1] == f"wrote {png} (t = 0.005, pressure)"
    assert drawn(png)


@pytest.mark.parametrize("layout, nproc", [("distributed", 2), ("pencils", 4)])
def test_paraview_opens_a_3d_run_with_its_grid_in_pieces_and_renders_it(tmp_path, layout, nproc):
    r = launch([ROOT / "demos" / "radial_relaxation.py", "--dim", 3, "--N", 16, "--t-end", 0.02, "--output",
                tmp_path / "ball", "--grid", layout], nproc=nproc, oversubscribe=nproc > 2)
    assert r.returncode == 0, r.stderr[-3000:]
    r = pvbatch(tmp_path / "ball", "--field", "speed")
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert readers(r.stdout) == [("fluid.pvd", "PVDReader"), ("fluid_0000.pvti", "XMLPartitionedImageDataReader"),
                                 ("network.pvd", "PVDReader"), ("network_0000.vtu", "XMLUnstructuredGridReader"),
                                 ("network.xdmf", "Xdmf3ReaderS")]
    assert "4096 points" in r.stdout  # the whole 16^3 grid from its pieces (slabs, or 2 x 2 pencils)
    assert drawn(tmp_path / "ball" / "paraview.png")
