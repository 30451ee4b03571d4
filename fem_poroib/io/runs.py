"""A run read back from its output folder alone: :func:`load_run` and the readers of each file.

``load_run("out/bleb")`` gives a :class:`Run`: the times of its snapshots, each structure's
positions and point fields and the fluid's fields at each of them, as numpy arrays, and the
scalars of the run's checkpoint.  No scene, no dolfinx: it reads the ``.pvd`` collections that
:mod:`fem_poroib.io.paraview` writes and the files they list.

=====================================  ==================================  =====================================
file                                   what                                read by
=====================================  ==================================  =====================================
``NAME.pvd``                           a series: (time, file) entries      :func:`read_pvd` (XML)
``NAME_NNNN.vtu``, a network           reference mesh (triangles or        ``meshio.read``
                                       tetrahedra), ``displacement``,
                                       ``force_density``
``NAME.xdmf`` + ``.h5``, a network     the same fields, one XDMF series    ``meshio.xdmf.TimeSeriesReader``,
                                                                           ``h5py``
``NAME_NNNN.vtu``, a curve             its points, one "line" cell per     ``meshio.read``
                                       segment, ``stretch``
``fluid_NNNN.vti`` (``.pvti`` and      ``velocity``, ``pressure`` on the   :func:`read_vti` (meshio reads no
``fluid_NNNN_pRRRR.vti`` pieces on a   periodic grid x_i = i h             VTK image data)
distributed grid)
``checkpoint.npz`` (``.ckpt/``)        the final state and its scalars     ``numpy.load``
=====================================  ==================================  =====================================

Curves written before they were ``.vtu`` files are ``.vtp`` polylines (:func:`read_vtp`).

Which series a folder's :class:`Run` reads: a run writes its series into
``DIR/unfinished-DATE-TIME/`` and moves it into ``DIR`` when it ends well, so a folder may hold
the series of the last run that ended well and, beside it, that of a run still writing, or of
one that failed or was stopped.  :func:`load_run` reads the series written last (the newest
modification time of its collections): a run in progress is seen up to its latest snapshot, as
someone watching it expects, and after a failed or stopped run its own series, the newest
results there are.  ``Run.status`` says which it is: ``"finished"`` (the folder's own series),
``"running"`` (an unfinished series while a live run holds the folder) or ``"unfinished"`` (a
failed or stopped run's).  ``load_run(DIR, unfinished=False)`` reads the folder's own series only;
an ``unfinished-*`` folder can be given itself.  A snapshot whose file has moved since (the run
ended well meanwhile) is read from ``DIR``, where it went.
"""

import base64
import json
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from . import ownership

__all__ = ["load_run", "Run", "StructureSeries", "FluidSeries", "Snapshot", "GridInfo", "read_pvd", "read_vti",
           "read_vtp", "UNFINISHED"]

UNFINISHED = "unfinished-"  # the prefix of the folder a run's series is written in until it ends well
FLUID = "fluid"  # the fluid's series
_TIME_TOL = 1e-9  # relative: snapshots this close in time are the same snapshot


# --- the files -----------------------------------------------------------------------------------

def read_pvd(path):
    """The entries of a ``.pvd`` collection: a list of (time, file name), in the file's order."""
    try:
        root = ET.parse(path).getroot()
        return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet") if d.get("file")]
    except (OSError, ET.ParseError, TypeError, ValueError) as exc:
        raise ParameterError("run", f"cannot read the collection {path} ({exc})") from None


def _decoded(da, dtype=np.float64):
    """The values of a base64 ``binary`` DataArray (a UInt32 byte count, then the data)."""
    raw = base64.b64decode(da.text.strip())
    n = int(np.frombuffer(raw[:4], dtype=np.uint32)[0])
    return np.frombuffer(raw[4:4 + n], dtype=dtype)


def read_vti(path):
    """Read a ``.vti`` or ``.pvti`` of the fluid: dict name → array in the solver's layout, ``[c, i, j(, k)]``
    for a vector (``velocity``; its 2-D padding component dropped), ``[i, j(, k)]`` for a scalar."""
    path = Path(path)
    root = ET.parse(path).getroot()
    if root.get("type") == "PImageData":  # the pieces of a distributed grid (overlapping by one plane)
        image = root.find("PImageData")
        whole = [int(v) for v in image.get("WholeExtent").split()]
        dim = 2 if whole[5] == whole[4] else 3
        n_whole = [whole[2 * a + 1] + 1 for a in range(dim)]
        vector = {da.get("Name"): int(da.get("NumberOfComponents", "1")) > 1 for da in image.iter("PDataArray")}
        out = {}
        for piece in image.iter("Piece"):
            first = [int(v) for v in piece.get("Extent").split()][0:2 * dim:2]
            for name, a in read_vti(path.parent / piece.get("Source")).items():
                shift = 1 if vector[name] else 0
                if name not in out:
                    out[name] = np.empty(a.shape[:shift] + tuple(n_whole))
                index = (slice(None),) * shift + tuple(slice(f, f + n) for f, n in zip(first, a.shape[shift:]))
                out[name][index] = a
        return out
    image = root.find("ImageData")
    ext = [int(v) for v in image.find("Piece").get("Extent").split()]
    whole = [int(v) for v in image.get("WholeExtent").split()]
    shape_xyz = [ext[2 * a + 1] - ext[2 * a] + 1 for a in range(3)]
    dim = 2 if whole[5] == whole[4] else 3
    out = {}
    for da in image.iter("DataArray"):
        values = _decoded(da)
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
    """Read a curve's ``.vtp`` polyline (what runs wrote before curves were ``.vtu`` files):
    (points (n, 3), stretch (n,), connectivity)."""
    piece = ET.parse(path).getroot().find("PolyData").find("Piece")
    pts = _decoded(piece.find("Points").find("DataArray")).reshape(-1, 3)
    conn = piece.find("Lines").find("DataArray")
    return pts, _decoded(piece.find("PointData").find("DataArray")), _decoded(conn, np.int64)


@dataclass(frozen=True)
class GridInfo:
    """The fluid's periodic grid as its files describe it: N^dim nodes x_i = i h, box side L = N h, and the
    names of the fields its snapshots hold."""

    dim: int
    N: int
    h: float
    fields: tuple = ()  # the names of the fields its files hold (velocity, pressure)

    @property
    def L(self):
        return self.N * self.h

    @property
    def x(self):
        """The nodes' coordinate along any axis, i h."""
        return np.arange(self.N) * self.h

    @classmethod
    def of(cls, path):
        root = ET.parse(path).getroot()
        image = root.find("ImageData") if root.find("ImageData") is not None else root.find("PImageData")
        whole = [int(v) for v in image.get("WholeExtent").split()]
        dim = 2 if whole[5] == whole[4] else 3
        names = tuple(da.get("Name") for da in image.iter() if da.tag in ("DataArray", "PDataArray"))
        return cls(dim=dim, N=whole[1] + 1, h=float(image.get("Spacing").split()[0]), fields=names)


# --- the series ------------------------------------------------------------------------------------

class _Series:
    """Snapshots listed by a ``.pvd`` (entries at the run's common times), read from ``folder``; a file
    gone from it since is read from ``fallback`` (where a run that ended well moved it)."""

    def __init__(self, name, entries, folder, fallback=None):
        self.name = name
        self.times = np.array([t for t, _ in entries])
        self.files = [f for _, f in entries]
        self._folder = Path(folder)
        self._fallback = Path(fallback) if fallback is not None else None

    def __len__(self):
        return len(self.files)

    def path(self, k):
        """The file of snapshot ``k``."""
        path = self._folder / self.files[k]
        if not path.exists() and self._fallback is not None and (self._fallback / self.files[k]).exists():
            return self._fallback / self.files[k]
        return path

    def _missing(self, k):
        return ParameterError("run", f"{self.path(k)} is gone (moved or removed while it was read); load the run again")


class StructureSeries(_Series):
    """A network's, a surface's or a curve's snapshots: ``points(k)``, its positions (n, dim) at snapshot
    ``k``, ``fields(k)`` its point fields, ``cells`` its mesh (one array of node indices per cell), ``kind``
    (``network``, ``surface``: triangles in 3-D, or ``curve``).

    A network's (a surface's) files hold its reference mesh and ``displacement`` q: its positions are s + q, every
    node once in input order (the order of the checkpoint's ``NAME__s``, ``NAME__q``).  A curve's hold
    its positions (the checkpoint's ``NAME__X``) and ``stretch``.
    """

    def __init__(self, name, entries, folder, fallback=None):
        super().__init__(name, entries, folder, fallback)
        self.dim = 3  # the run's dimension, which the Run sets: the files pad 2-D points and vectors with z = 0
        self._cached = (None, None)
        first = self._read(0)
        self.cell_type, self.cells = first[1]
        surface = self.cell_type == "triangle" and np.any(first[0][:, 2] != 0)  # triangles in 3-D
        self.kind = "curve" if self.cell_type == "line" else "surface" if surface else "network"

    def _read(self, k):
        """(points (n, 3), (cell type, cells), point data) of snapshot ``k``, the last one read kept."""
        if self._cached[0] == k:
            return self._cached[1]
        path = self.path(k)
        try:
            if path.suffix == ".vtp":
                pts, stretch, conn = read_vtp(path)
                ring = conn[:-1] if len(conn) > 1 and conn[0] == conn[-1] else conn
                read = (pts, ("line", np.stack([ring, np.roll(ring, -1)], axis=1)), {"stretch": stretch})
            else:
                import meshio

                mesh = meshio.read(path)
                read = (mesh.points, (mesh.cells[0].type, mesh.cells[0].data), dict(mesh.point_data))
        except FileNotFoundError:
            raise self._missing(k) from None
        self._cached = (k, read)
        return read

    def reference(self):
        """A network's reference positions s (n, dim); a curve's positions at the first snapshot."""
        return np.array(self._read(0)[0][:, :self.dim])

    def points(self, k):
        """The positions (n, dim) at snapshot ``k``."""
        pts, _, data = self._read(k)
        pts = pts[:, :self.dim]
        return pts + data["displacement"][:, :self.dim] if self.kind != "curve" else np.array(pts)

    def fields(self, k):
        """The point fields at snapshot ``k``: name → (n,) or (n, dim) array."""
        return {name: np.array(a[:, :self.dim] if a.ndim == 2 else a) for name, a in self._read(k)[2].items()}


class FluidSeries(_Series):
    """The fluid's snapshots on its grid (``grid``, a :class:`GridInfo`): ``fields(k)``, name → array in the
    solver's layout (``velocity`` [c, i, j(, k)], ``pressure`` [i, j(, k)])."""

    def __init__(self, entries, folder, fallback=None):
        super().__init__(FLUID, entries, folder, fallback)
        self.grid = GridInfo.of(self.path(0))

    def fields(self, k):
        try:
            return read_vti(self.path(k))
        except FileNotFoundError:
            raise self._missing(k) from None


# --- the run ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Snapshot:
    """Snapshot ``index`` of a :class:`Run`, at time ``t``; its arrays are read when asked for."""

    run: "Run"
    index: int
    t: float

    def points(self, name):
        return self.run.structures[name].points(self.index)

    def fields(self, name):
        return self.run.structures[name].fields(self.index)

    def fluid(self):
        return self.run.fluid(self.index)


def _collections(folder):
    """The ``.pvd`` files directly in ``folder``."""
    try:
        return sorted(p for p in Path(folder).iterdir() if p.suffix == ".pvd" and p.is_file())
    except OSError:
        return []


def _written(folder):
    """When the series in ``folder`` was last written: its collections' newest modification time."""
    times = []
    for p in _collections(folder):
        try:
            times.append(p.stat().st_mtime)
        except OSError:
            pass
    return max(times, default=None)


def _choose(folder, unfinished):
    """(the folder whose series to read, its status): see the module's notes."""
    own = _written(folder)
    candidates = [] if own is None else [(own, folder)]
    if unfinished and not folder.name.startswith(UNFINISHED):
        for sub in sorted(p for p in folder.glob(UNFINISHED + "*") if p.is_dir()):
            written = _written(sub)
            if written is not None:
                candidates.append((written, sub))
    if not candidates:
        what = "is not a folder" if not folder.is_dir() else "holds no series (no .pvd file" + (
            ", in it or in an unfinished-* folder" if unfinished else "") + ")"
        if not folder.exists():
            what = "does not exist"
        raise ParameterError("run", f"{folder} {what}; give the --output folder of a run")
    _, source = max(candidates, key=lambda c: c[0])
    if source == folder and not folder.name.startswith(UNFINISHED):
        return source, "finished"
    holder = ownership.holder(source.parent)  # the live run that holds the folder, if any
    started = _stamp(source.name)
    mine = holder is not None and started is not None and started >= int(holder.get("started", 0)) - 1
    return source, "running" if mine else "unfinished"


def _stamp(name):
    """When the run that made the folder ``unfinished-DATE-TIME[-k]`` started writing it (seconds since the
    epoch, to the second), or None."""
    try:
        return time.mktime(time.strptime(name[len(UNFINISHED):][:15], "%Y%m%d-%H%M%S"))
    except ValueError:
        return None


def _common_times(series):
    """The times at which every series has a snapshot (a run in progress may be one ahead in some)."""
    common = None
    for entries in series.values():
        times = [t for t, _ in entries]
        if common is None:
            common = times
        else:
            common = [t for t in common if any(abs(t - u) <= _TIME_TOL * max(1.0, abs(t)) for u in times)]
    return common or []


def _at(entries, times):
    """The entries of a series at ``times`` (its last one at each, as a restarted series lists)."""
    out = []
    for t in times:
        matches = [e for e in entries if abs(e[0] - t) <= _TIME_TOL * max(1.0, abs(t))]
        out.append(matches[-1])
    return out


class Run:
    """A run's output folder read back (:func:`load_run`).

    * ``times``: the snapshot times (those every series holds), ``len(run)`` of them;
    * ``structures``: name → :class:`StructureSeries` (``points(k)``, ``fields(k)``, ``cells``, ``kind``);
    * ``fluid(k)``: the fluid's fields at snapshot ``k`` (None without a fluid); ``grid``: its
      :class:`GridInfo`;
    * ``run[k]``, ``run[::10]`` and ``for snapshot in run``: :class:`Snapshot` objects;
    * ``summary``: the checkpoint's scalars (``t``, ``steps``, ``dt``, ``integrator``, ...) if the folder
      holds its ``checkpoint.npz`` (or ``checkpoint.ckpt``); ``summaries``: the JSON files in the folder
      (a demo's summary, by file stem);
    * ``folder`` (as given), ``source`` (the folder read) and ``status`` (see the module's notes).
    """

    def __init__(self, folder, unfinished=True):
        self.folder = Path(folder)
        self.source, self.status = _choose(self.folder, unfinished)
        fallback = self.source.parent if self.source.name.startswith(UNFINISHED) else None
        entries = {p.stem: read_pvd(p) for p in _collections(self.source)}
        entries = {name: e for name, e in entries.items() if e}
        self.times = np.array(_common_times(entries))
        if not len(self.times):
            raise ParameterError("run", f"the series in {self.source} hold no snapshot at a common time")
        fluid = entries.pop(FLUID, None)
        self._fluid = None if fluid is None else FluidSeries(_at(fluid, self.times), self.source, fallback)
        self.grid = None if self._fluid is None else self._fluid.grid
        self.structures = {name: StructureSeries(name, _at(e, self.times), self.source, fallback)
                           for name, e in entries.items()}
        tetrahedra = any(s.cell_type == "tetra" for s in self.structures.values())
        self.dim = self.grid.dim if self.grid is not None else (3 if tetrahedra else 2)
        for s in self.structures.values():
            s.dim = self.dim
        self.summary = self._checkpoint_scalars()
        self.summaries = self._json()

    def _checkpoint_scalars(self):
        for path in (self.folder / "checkpoint.npz", self.folder / "checkpoint.ckpt" / "manifest.npz"):
            if path.is_file():
                try:
                    with np.load(path) as data:
                        return {k: data[k].item() for k in data.files if data[k].ndim == 0}
                except (OSError, ValueError):
                    return {}
        return {}

    def _json(self):
        out = {}
        for path in sorted(self.folder.glob("*.json")):
            try:
                out[path.stem] = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
        return out

    def __len__(self):
        return len(self.times)

    def __getitem__(self, k):
        """Snapshot ``k`` (negative from the end), or a list of them for a slice (``run[::10]``)."""
        if isinstance(k, slice):
            return [self[i] for i in range(len(self))[k]]
        k = range(len(self))[k]
        return Snapshot(self, k, float(self.times[k]))

    def __iter__(self):
        return (self[k] for k in range(len(self)))

    def fluid(self, k):
        """The fluid's fields at snapshot ``k`` (name → array, the solver's layout), None without a fluid."""
        return None if self._fluid is None else self._fluid.fields(k)

    def fluid_path(self, k):
        return None if self._fluid is None else self._fluid.path(k)

    def describe(self):
        """One line: what the run holds and which series was read."""
        where = {"finished": "", "running": f", a run in progress (its series in {self.source})",
                 "unfinished": f", a run that did not end well (its series in {self.source})"}[self.status]
        return (f"{self.folder}: {len(self)} snapshots, t = {self.times[0]:g} to {self.times[-1]:g}; "
                f"{', '.join(self.structures) or 'no structure'}{', fluid' if self.grid else ''}{where}")

    def __repr__(self):
        return f"<Run {self.describe()}>"


def load_run(folder, unfinished=True):
    """The run whose ParaView series are in ``folder`` (its ``--output``), as a :class:`Run`; with
    ``unfinished`` (default) the newest series there, a run's in progress included (see the module's
    notes).  A folder that holds no series is a one-line :class:`ParameterError` (``run``)."""
    return Run(folder, unfinished)
