"""Files users open in ParaView: the network over time (XDMF) and the Eulerian fields (VTK ImageData).

* :class:`NetworkXDMF` writes the network mesh once and, at each call, its displacement q
  and its elastic force density F = F̃/dA (eq. 33) with dolfinx's XDMF writer (XDMF + HDF5,
  collective).  Open ``<name>.xdmf`` in ParaView and "Warp By Vector" with ``displacement``.
* :class:`GridVTK` writes the velocity (and the pressure, when given) on the periodic grid
  as one ``.vti`` file per snapshot and a ``.pvd`` collection that ParaView reads as a time
  series (rank 0 only: the grid is replicated).
* :class:`CurveVTK` writes a closed curve (membrane, cortex) as a VTK PolyData polyline, one
  ``.vtp`` per snapshot and a ``.pvd`` collection (rank 0: curves are replicated).

Nothing is left half-written under a final name: the XDMF pair is written in a hidden
``.<name>.partial`` folder beside its destination and moved into place by ``close()`` (a run
killed before then leaves only that folder); every ``.vti`` file and every update of the
``.pvd`` collection is written atomically.
"""

import base64
import os
import shutil
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

from .errors import ParameterError
from .io import save_bytes_atomic

__all__ = ["NetworkXDMF", "GridVTK", "CurveVTK", "read_vti", "read_vtp"]


class NetworkXDMF:
    """Network displacement and force density over time, as ``<folder>/<name>.xdmf`` (+ ``.h5``)."""

    def __init__(self, network, folder, name="network", system=None):
        self.network = network
        self.system = system
        self.folder = Path(folder)
        self.name = name
        comm = network.comm
        self._partial = self.folder / f".{name}.partial"
        error = None
        if comm.rank == 0:
            try:
                shutil.rmtree(self._partial, ignore_errors=True)
                self._partial.mkdir(parents=True)
            except OSError as exc:
                error = ParameterError("output", f"cannot write there ({exc.strerror or exc})", str(self.folder))
        error = comm.bcast(error, root=0)  # every rank raises, none waits for the others
        if error is not None:
            raise error
        self._file = XDMFFile(comm, str(self._partial / f"{name}.xdmf"), "w")
        self._file.write_mesh(network.mesh)
        self._density = fem.Function(network.V, name="force_density")
        d = network.dim
        self._density_owned = self._density.x.array[: network.n_owned * d].reshape(-1, d)

    def write(self, t):
        net = self.network
        self._file.write_function(net.q, t)
        if self.system is not None:
            F = self.system.forces_on(self.network)
            np.divide(F, net.dA[:, None], out=self._density_owned)
            self._density.x.scatter_forward()
            self._file.write_function(self._density, t)

    def close(self):
        self._file.close()
        comm = self.network.comm
        comm.barrier()
        if comm.rank == 0:
            for suffix in (".h5", ".xdmf"):  # the data first, then the file that points at it
                os.replace(self._partial / f"{self.name}{suffix}", self.folder / f"{self.name}{suffix}")
            shutil.rmtree(self._partial, ignore_errors=True)
        comm.barrier()
        return self.folder / f"{self.name}.xdmf"


def _b64(array):
    raw = np.ascontiguousarray(array).tobytes()
    header = np.array([len(raw)], dtype=np.uint32).tobytes()
    return base64.b64encode(header + raw).decode()


class _Collection:
    """Numbered snapshot files ``<folder>/<name>_NNNN.<ext>`` listed in ``<name>.pvd`` (rank 0 writes)."""

    def __init__(self, folder, name, ext, comm=None):
        self.folder = Path(folder)
        self.name = name
        self.ext = ext
        self.rank = 0 if comm is None else comm.rank
        self.entries = []

    def _add(self, t, xml):
        fname = f"{self.name}_{len(self.entries):04d}.{self.ext}"
        save_bytes_atomic(self.folder / fname, xml.encode())
        self.entries.append((float(t), fname))
        items = "\n".join(f'<DataSet timestep="{tt!r}" part="0" file={quoteattr(f)}/>' for tt, f in self.entries)
        pvd = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
               f"{items}\n</Collection>\n</VTKFile>\n")
        save_bytes_atomic(self.folder / f"{self.name}.pvd", pvd.encode())
        return self.folder / fname


class GridVTK(_Collection):
    """Eulerian velocity (and pressure) snapshots as ``<folder>/<name>_NNNN.vti`` and ``<name>.pvd``."""

    def __init__(self, grid, folder, name="fluid", comm=None):
        super().__init__(folder, name, "vti", comm)
        self.grid = grid

    def write(self, t, u, p=None):
        if self.rank != 0:
            return None
        g = self.grid
        d, N = g.dim, g.N
        # VTK ImageData is x-fastest: our arrays are [c, i(x), j(y), (k(z))], so transpose the axes
        order = tuple(range(d - 1, -1, -1))
        vel = np.stack([u[c].transpose(order) for c in range(d)] + ([np.zeros_like(u[0]).T] if d == 2 else []),
                       axis=-1)
        extent = " ".join(f"0 {N - 1}" for _ in range(d)) + (" 0 0" if d == 2 else "")
        spacing = " ".join([repr(g.h)] * d) + (" 1" if d == 2 else "")
        arrays = [f'<DataArray type="Float64" Name="velocity" NumberOfComponents="3" format="binary">'
                  f"{_b64(vel)}</DataArray>"]
        if p is not None:
            arrays.append(f'<DataArray type="Float64" Name="pressure" format="binary">{_b64(p.transpose(order))}'
                          "</DataArray>")
        xml = (
            '<?xml version="1.0"?>\n<VTKFile type="ImageData" version="0.1" byte_order="LittleEndian" '
            'header_type="UInt32">\n'
            f'<ImageData WholeExtent="{extent}" Origin="0 0 0" Spacing="{spacing}">\n'
            f'<Piece Extent="{extent}">\n<PointData Vectors="velocity">\n' + "\n".join(arrays) +
            "\n</PointData>\n</Piece>\n</ImageData>\n</VTKFile>\n"
        )
        return self._add(t, xml)


class CurveVTK(_Collection):
    """A closed curve as a polyline over time: ``<folder>/<name>_NNNN.vtp`` and ``<name>.pvd``.

    Each snapshot holds the points (z = 0 in 2-D) and a ``stretch`` point field |∂X/∂s| (the
    mean length ratio of the two segments at the point), so that the membrane's stretching over
    a bleb can be coloured in ParaView.
    """

    def __init__(self, curve, folder, name, comm=None):
        super().__init__(folder, name, "vtp", comm)
        self.curve = curve
        self._seg0 = np.linalg.norm(np.roll(curve.s, -1, axis=0) - curve.s, axis=1)

    def write(self, t):
        if self.rank != 0:
            return None
        X = np.asarray(self.curve.X, dtype=np.float64)
        n = len(X)
        pts = np.hstack([X, np.zeros((n, 3 - X.shape[1]))])
        ratio = np.linalg.norm(np.roll(X, -1, axis=0) - X, axis=1) / self._seg0
        stretch = 0.5 * (ratio + np.roll(ratio, 1))
        conn = np.append(np.arange(n), 0).astype(np.int64)  # closed: back to the first point
        xml = ('<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian" '
               'header_type="UInt32">\n<PolyData>\n'
               f'<Piece NumberOfPoints="{n}" NumberOfLines="1">\n'
               f'<PointData Scalars="stretch"><DataArray type="Float64" Name="stretch" format="binary">'
               f"{_b64(stretch)}</DataArray></PointData>\n"
               f'<Points><DataArray type="Float64" NumberOfComponents="3" format="binary">{_b64(pts)}'
               "</DataArray></Points>\n"
               f'<Lines><DataArray type="Int64" Name="connectivity" format="binary">{_b64(conn)}</DataArray>\n'
               f'<DataArray type="Int64" Name="offsets" format="binary">{_b64(np.array([n + 1], np.int64))}'
               "</DataArray></Lines>\n</Piece>\n</PolyData>\n</VTKFile>\n")
        return self._add(t, xml)


def read_vti(path):
    """Read back a ``.vti`` written by :class:`GridVTK`: dict name → array in our [c, i, j(, k)] layout."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    image = root.find("ImageData")
    ext = [int(v) for v in image.get("WholeExtent").split()]
    shape_xyz = [ext[2 * a + 1] - ext[2 * a] + 1 for a in range(3)]
    dim = 2 if shape_xyz[2] == 1 else 3
    out = {}
    for da in image.iter("DataArray"):
        raw = base64.b64decode(da.text.strip())
        n = int(np.frombuffer(raw[:4], dtype=np.uint32)[0])
        values = np.frombuffer(raw[4:4 + n], dtype=np.float64)
        ncomp = int(da.get("NumberOfComponents", "1"))
        vtk_shape = tuple(reversed(shape_xyz[:dim]))
        arr = values.reshape(vtk_shape + ((ncomp,) if ncomp > 1 else ()))
        order = tuple(range(dim - 1, -1, -1))
        if ncomp > 1:
            out[da.get("Name")] = np.stack([arr[..., c].transpose(order) for c in range(dim)])
        else:
            out[da.get("Name")] = arr.transpose(order)
    return out


def read_vtp(path):
    """Read back a ``.vtp`` written by :class:`CurveVTK`: (points (n, 3), stretch (n,), connectivity)."""
    import xml.etree.ElementTree as ET

    def array(da):
        raw = base64.b64decode(da.text.strip())
        n = int(np.frombuffer(raw[:4], dtype=np.uint32)[0])
        return np.frombuffer(raw[4:4 + n], dtype=np.float64 if da.get("type") == "Float64" else np.int64)

    piece = ET.parse(path).getroot().find("PolyData").find("Piece")
    pts = array(piece.find("Points").find("DataArray")).reshape(-1, 3)
    return pts, array(piece.find("PointData").find("DataArray")), array(piece.find("Lines").find("DataArray"))
