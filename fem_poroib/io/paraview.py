"""Files users open in ParaView: the network over time (XDMF) and the Eulerian fields (VTK ImageData).

* :class:`NetworkXDMF` writes the network mesh once and, at each call, its displacement q
  and its elastic force density F = F̃/dA (eq. 33) with dolfinx's XDMF writer (XDMF + HDF5,
  collective).  Open ``<name>.xdmf`` in ParaView and "Warp By Vector" with ``displacement``.
* :class:`GridVTK` writes the velocity (and the pressure, when given) on the periodic grid
  as one ``.vti`` file per snapshot and a ``.pvd`` collection that ParaView reads as a time
  series (rank 0 only: the grid is replicated).
* :class:`CurveVTK` writes a closed curve (membrane, cortex) as a VTK PolyData polyline, one
  ``.vtp`` per snapshot and a ``.pvd`` collection (rank 0: curves are replicated).
* :class:`ParaViewOutput` writes all of a system at once: the grid's velocity and pressure, each
  curve and each network under its name (what the demos' ``--output DIR`` writes).

Nothing is left half-written under a final name: the XDMF pair is written in a hidden
``.<name>.partial`` folder beside its destination and moved into place by ``close()`` (a run
killed before then leaves only that folder); every ``.vti`` file and every update of the
``.pvd`` collection is written atomically.
"""

import base64
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

from ..errors import ParameterError
from ..structures import Curve, Network
from .files import save_bytes_atomic

__all__ = ["NetworkXDMF", "GridVTK", "CurveVTK", "ParaViewOutput", "read_vti", "read_vtp"]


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
    """Eulerian velocity (and pressure) snapshots as ``<folder>/<name>_NNNN.vti`` and ``<name>.pvd``.

    With a distributed grid (``local_slice``: this rank's x-slab, from
    ``FluidCoupling.local_slice``, on more than one rank) every rank writes its own piece
    ``<name>_NNNN_pRRRR.vti`` (its slab and the next rank's first plane, so that ParaView draws the
    cells between slabs) and rank 0 writes the ``<name>_NNNN.pvti`` that lists them; the ``.pvd``
    then points at the ``.pvti`` files.  No rank ever holds more than its slab.
    """

    def __init__(self, grid, folder, name="fluid", comm=None, local_slice=None):
        super().__init__(folder, name, "vti", comm)
        self.grid = grid
        self.comm = comm
        self.lo, self.hi = 0, grid.N
        if local_slice is not None:
            self.lo, self.hi = int(local_slice[0].start), int(local_slice[0].stop)
        self.pieces = (self.lo, self.hi) != (0, grid.N)
        if self.pieces:
            self.ext = "pvti"

    def _image(self, fields, x_range):
        """The XML of one ImageData file holding ``fields`` (name → array [c, i, j(, k)] or [i, j(, k)]) on x_range."""
        g = self.grid
        d, N = g.dim, g.N
        order = tuple(range(d - 1, -1, -1))  # VTK ImageData is x-fastest: our arrays are [c, i(x), j(y), (k(z))]
        arrays = []
        for name, a in fields.items():
            if a.ndim == d + 1:
                vel = np.stack([a[c].transpose(order) for c in range(d)]
                               + ([np.zeros_like(a[0]).T] if d == 2 else []), axis=-1)
                arrays.append(f'<DataArray type="Float64" Name="{name}" NumberOfComponents="3" format="binary">'
                              f"{_b64(vel)}</DataArray>")
            else:
                arrays.append(f'<DataArray type="Float64" Name="{name}" format="binary">{_b64(a.transpose(order))}'
                              "</DataArray>")
        whole = self._extent((0, N - 1))
        piece = self._extent(x_range)
        return ('<?xml version="1.0"?>\n<VTKFile type="ImageData" version="0.1" byte_order="LittleEndian" '
                'header_type="UInt32">\n'
                f'<ImageData WholeExtent="{whole}" Origin="0 0 0" Spacing="{self._spacing()}">\n'
                f'<Piece Extent="{piece}">\n<PointData Vectors="velocity">\n' + "\n".join(arrays) +
                "\n</PointData>\n</Piece>\n</ImageData>\n</VTKFile>\n")

    def _extent(self, x_range):
        g = self.grid
        return f"{x_range[0]} {x_range[1]} " + " ".join(f"0 {g.N - 1}" for _ in range(g.dim - 1)) + \
            (" 0 0" if g.dim == 2 else "")

    def _spacing(self):
        g = self.grid
        return " ".join([repr(g.h)] * g.dim) + (" 1" if g.dim == 2 else "")

    def write(self, t, u, p=None):
        """Write one snapshot (collective with a distributed grid: u, p are then this rank's slabs)."""
        fields = {"velocity": u} if p is None else {"velocity": u, "pressure": p}
        if not self.pieces:
            if self.rank != 0:
                return None
            return self._add(t, self._image(fields, (0, self.grid.N - 1)))
        return self._write_pieces(t, fields)

    def _write_pieces(self, t, fields):
        comm, N = self.comm, self.grid.N
        slabs = comm.allgather((self.lo, self.hi))
        upper = [lo for lo, _ in slabs].index(self.hi % N)  # the rank whose first plane follows mine
        lower = [hi % N for _, hi in slabs].index(self.lo)
        extended = {}
        for name, a in fields.items():  # my slab and the next slab's first plane (not across the seam)
            first = np.ascontiguousarray(a[:, :1] if a.ndim == self.grid.dim + 1 else a[:1])
            after = np.empty_like(first)
            comm.Sendrecv(first, dest=lower, sendtag=21, recvbuf=after, source=upper, recvtag=21)
            axis = 1 if a.ndim == self.grid.dim + 1 else 0
            extended[name] = np.concatenate([a, after], axis=axis) if self.hi < N else a
        stop = self.hi if self.hi < N else N - 1
        index = len(self.entries)
        piece = f"{self.name}_{index:04d}_p{comm.rank:04d}.vti"
        save_bytes_atomic(self.folder / piece, self._image(extended, (self.lo, stop)).encode())
        extents = comm.gather((self.lo, stop, piece), root=0)
        if self.rank != 0:
            self.entries.append((float(t), None))
            return None
        point = "".join(f'<PDataArray type="Float64" Name="{name}"'
                        + (' NumberOfComponents="3"' if a.ndim == self.grid.dim + 1 else "") + "/>\n"
                        for name, a in fields.items())
        listing = "".join(f'<Piece Extent="{self._extent((a, b))}" Source={quoteattr(f)}/>\n' for a, b, f in extents)
        xml = ('<?xml version="1.0"?>\n<VTKFile type="PImageData" version="0.1" byte_order="LittleEndian" '
               'header_type="UInt32">\n'
               f'<PImageData WholeExtent="{self._extent((0, N - 1))}" GhostLevel="0" Origin="0 0 0" '
               f'Spacing="{self._spacing()}">\n<PPointData Vectors="velocity">\n{point}</PPointData>\n'
               f"{listing}</PImageData>\n</VTKFile>\n")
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


class ParaViewOutput:
    """A system's ParaView files in ``folder``: ``<name>.xdmf`` for each network of ``structures``
    (name → structure), ``<name>.pvd`` for each curve, and ``fluid.pvd`` for the grid's velocity and
    pressure if the system has a fluid.

    With ``force_density`` the networks' files also hold their force density F = F̃/dA.  ``write``
    is collective; ``close`` moves the networks' files into place and returns their paths.
    """

    def __init__(self, system, structures, folder, force_density=False):
        comm = system.comm
        fluid = system.fluid
        self.system = system
        self.networks = [NetworkXDMF(s, folder, name, system=system if force_density else None)
                         for name, s in structures.items() if isinstance(s, Network)]
        self.curves = [CurveVTK(s, folder, name, comm) for name, s in structures.items() if isinstance(s, Curve)]
        self.fluid = None if fluid is None else GridVTK(fluid.grid, folder, "fluid", comm, fluid.local_slice)

    def write(self, t, fields=None):
        """One snapshot at time t; ``fields``: the grid's (u, p) if already computed, else they are solved for."""
        for w in self.networks + self.curves:
            w.write(t)
        if self.fluid is not None:
            u, p = self.system.pressure() if fields is None else fields
            self.fluid.write(t, u, p)

    def close(self):
        return [w.close() for w in self.networks]


def read_vti(path):
    """Read back a ``.vti`` or ``.pvti`` written by :class:`GridVTK`: dict name → array in our [c, i, j(, k)] layout."""
    path = Path(path)
    root = ET.parse(path).getroot()
    if root.get("type") == "PImageData":  # the pieces of a distributed grid (overlapping by one plane)
        image = root.find("PImageData")
        n_whole = int(image.get("WholeExtent").split()[1]) + 1
        vector = {da.get("Name"): int(da.get("NumberOfComponents", "1")) > 1 for da in image.iter("PDataArray")}
        out = {}
        for piece in image.iter("Piece"):
            x0 = int(piece.get("Extent").split()[0])
            for name, a in read_vti(path.parent / piece.get("Source")).items():
                axis = 1 if vector[name] else 0
                if name not in out:
                    shape = list(a.shape)
                    shape[axis] = n_whole
                    out[name] = np.empty(shape)
                index = [slice(None)] * a.ndim
                index[axis] = slice(x0, x0 + a.shape[axis])
                out[name][tuple(index)] = a
        return out
    image = root.find("ImageData")
    ext = [int(v) for v in image.find("Piece").get("Extent").split()]
    whole = [int(v) for v in image.get("WholeExtent").split()]
    shape_xyz = [ext[2 * a + 1] - ext[2 * a] + 1 for a in range(3)]
    dim = 2 if whole[5] == whole[4] else 3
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

    def array(da):
        raw = base64.b64decode(da.text.strip())
        n = int(np.frombuffer(raw[:4], dtype=np.uint32)[0])
        return np.frombuffer(raw[4:4 + n], dtype=np.float64 if da.get("type") == "Float64" else np.int64)

    piece = ET.parse(path).getroot().find("PolyData").find("Piece")
    pts = array(piece.find("Points").find("DataArray")).reshape(-1, 3)
    return pts, array(piece.find("PointData").find("DataArray")), array(piece.find("Lines").find("DataArray"))
