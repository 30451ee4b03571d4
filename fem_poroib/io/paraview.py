"""Files users open in ParaView: the network over time (XDMF) and the Eulerian fields (VTK ImageData).

* :class:`NetworkXDMF` writes the network mesh once and, at each call, its displacement q
  and its elastic force density F = F̃/dA (eq. 33) with dolfinx's XDMF writer (XDMF + HDF5,
  collective).  Open ``<name>.xdmf`` in ParaView and "Warp By Vector" with ``displacement``.
  dolfinx writes one time series per field; ``close()`` joins them into one, each snapshot
  holding every field, which ParaView and ``meshio.xdmf.TimeSeriesReader`` both read.
* :class:`NetworkVTU` writes the same fields as one VTK UnstructuredGrid ``.vtu`` per snapshot
  and a ``.pvd`` collection (the network gathered on rank 0): the files ``meshio.read`` opens
  (it reads no XDMF time series; ``meshio.read`` of an XDMF file takes a single mesh only).
* :class:`GridVTK` writes the velocity (and the pressure, when given) on the periodic grid
  as one ``.vti`` file per snapshot and a ``.pvd`` collection that ParaView reads as a time
  series (rank 0 only: the grid is replicated).
* :class:`CurveVTK` writes a closed curve (membrane, cortex) as a polyline of VTK line cells, one
  ``.vtu`` per snapshot (which ``meshio.read`` opens: "line" cells) and a ``.pvd`` collection (rank 0:
  curves are replicated).

Every file is read back, from the folder alone, by :func:`fem_poroib.io.runs.load_run` (a run's
snapshots as numpy arrays); the ``.vti`` images by :func:`~fem_poroib.io.runs.read_vti` (meshio
reads no VTK image data).
* :class:`ParaViewOutput` writes all of a system at once: the grid's velocity and pressure, each
  curve and each network under its name, the networks both ways (what the demos' and
  ``fem-poroib run``'s ``--output DIR`` write).

Nothing is left half-written under a final name: the XDMF pair is written in a hidden
``.<name>.partial`` folder beside its destination and moved into place by ``close()`` (a run
killed before then leaves only that folder); every ``.vti`` file and every update of the
``.pvd`` collection is written atomically.  :class:`ParaViewOutput` writes a whole run's series
beside the one already in its folder, in ``unfinished-<date>-<time>/``, and moves it into place
only when the run ends well: a run that fails, is stopped or is killed leaves the earlier series
whole and its own in that folder.

A write that fails (a full disk, a file-size limit, a folder that vanished) raises the same
one-line :class:`~fem_poroib.io.files.FileWriteError` on every rank together, naming the file; the
files written before are kept, and the XDMF pair being written is removed (the previous pair, if
any, stays).  HDF5 is asked beforehand whether the data fits (free space, the file-size limit) and
its error printing is silenced while it writes, so no diagnostics reach the terminal.

A series continues over a restart: with ``t_start`` (the time the run restarts from) the
snapshots of an earlier run at times up to ``t_start`` are kept, later ones and their files
dropped, and this run's snapshots appended (the XDMF pair's kept snapshots are copied into the
new pair when it is closed; from another folder, the ``source``, the other files are linked).
Without it, a run replaces the series: a single writer removes the earlier run's files once its
first snapshot is written, :class:`ParaViewOutput` when it is closed.  Either way a snapshot at
time t replaces those of the series at t or after.
"""

import atexit
import base64
import copy
import ctypes
import errno
import os
import re
import shutil
import sys
import time
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from dolfinx import fem
from dolfinx.io import XDMFFile

from .. import compat
from ..errors import ParameterError, first_error, raise_together
from ..structures import Curve, Network
from .files import FileWriteError, room_for, save_bytes_atomic, write_error
from .runs import UNFINISHED, read_vti, read_vtp  # noqa: F401  (the readers, here too for older callers)

__all__ = ["NetworkXDMF", "NetworkVTU", "GridVTK", "CurveVTK", "ParaViewOutput", "read_vti", "read_vtp"]

_TIME_TOL = 1e-9        # relative: snapshots this close in time are the same snapshot
_MARGIN = 1 << 16       # bytes a write needs beyond its data: HDF5's metadata, the .xdmf text
_MESH_XPOINTER = "xpointer(/Xdmf/Domain/Grid[@GridType='Uniform'][1]/*[self::Topology or self::Geometry])"


def _at_or_after(t, t0):
    return t >= t0 - _TIME_TOL * max(1.0, abs(t0))


def _at_or_before(t, t0):
    return t <= t0 + _TIME_TOL * max(1.0, abs(t0))


# --- HDF5 ---------------------------------------------------------------------------------------

_hdf5 = None


def _hdf5_libraries():
    """The HDF5 C libraries loaded in this process (dolfinx's), for their error-printing switch."""
    global _hdf5
    if _hdf5 is None:
        _hdf5 = []
        try:
            with open("/proc/self/maps") as fh:
                paths = sorted({line.split()[-1] for line in fh if "libhdf5" in line and ".so" in line})
        except OSError:  # not Linux: HDF5 prints its diagnostics
            paths = []
        for path in paths:
            if re.search(r"_(hl|cpp|fortran)", os.path.basename(path)):
                continue
            try:
                lib = ctypes.CDLL(path)
                lib.H5Eget_auto2.argtypes = [ctypes.c_int64, ctypes.POINTER(ctypes.c_void_p),
                                             ctypes.POINTER(ctypes.c_void_p)]
                lib.H5Eset_auto2.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p]
            except (OSError, AttributeError):
                continue
            _hdf5.append(lib)
    return _hdf5


@contextmanager
def _hdf5_quiet():
    """HDF5's automatic printing of its error stack off (``H5Eset_auto2(H5E_DEFAULT, NULL, NULL)``), then
    back as it was: a failed write becomes one Python exception, not pages of HDF5-DIAG lines."""
    saved = []
    for lib in _hdf5_libraries():
        func, data = ctypes.c_void_p(), ctypes.c_void_p()
        if lib.H5Eget_auto2(0, ctypes.byref(func), ctypes.byref(data)) >= 0 and lib.H5Eset_auto2(0, None, None) >= 0:
            saved.append((lib, func, data))
    try:
        yield
    finally:
        for lib, func, data in saved:
            lib.H5Eset_auto2(0, func, data)


def _write_xml(root, path):
    ET.indent(root, space="  ")
    text = ('<?xml version="1.0"?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
            + ET.tostring(root, encoding="unicode") + "\n")
    save_bytes_atomic(path, text.encode(), "output", create=False)


def _check_continuable(xdmf):
    """Refuse, before the run, an earlier XDMF pair that cannot be continued (unreadable, its .h5 missing)."""
    import h5py

    try:
        ET.parse(xdmf)
        with h5py.File(xdmf.with_suffix(".h5"), "r"):
            pass
    except (OSError, ET.ParseError) as exc:
        raise ParameterError("output", f"cannot continue the series in {xdmf} ({exc}); move it away or write to "
                             "another folder") from None


def _mesh_refs(parts):
    return [(p.tag, sorted(p.attrib.items()), [(i.text or "").strip() for i in p.iter("DataItem")]) for p in parts]


def _continue_series(old_xdmf, new_xdmf, t_start, t_first):
    """Put the snapshots of the pair ``old_xdmf`` (+ .h5) at times <= t_start and < t_first in front of
    those of the new pair, copying their data into the new .h5 (rank 0, both files closed).

    Each kept snapshot names its own mesh (the earlier run's: its node order may differ from this
    run's, e.g. on another number of ranks); datasets equal to the new file's are shared.
    """
    import h5py

    tree = ET.parse(new_xdmf)
    xi = compat.xinclude_namespace(tree.getroot())  # dolfinx 0.5 and 0.9 write different ones (compat)
    ET.register_namespace("xi", xi)  # written back with the file's own prefix and namespace
    old_domain = ET.parse(old_xdmf).getroot().find("Domain")
    new_domain = tree.getroot().find("Domain")
    old_mesh = next(g for g in old_domain.findall("Grid") if g.get("GridType") == "Uniform")
    mesh_parts = [e for e in old_mesh if e.tag in ("Topology", "Geometry")]
    new_mesh = next(g for g in new_domain.findall("Grid") if g.get("GridType") == "Uniform")
    new_mesh_parts = [e for e in new_mesh if e.tag in ("Topology", "Geometry")]
    new_h5_name = new_xdmf.with_suffix(".h5").name
    copied, sources = {}, {}
    with h5py.File(new_xdmf.with_suffix(".h5"), "a") as new_h5:
        def relocate(text):
            fname, path = text.strip().split(":", 1)
            if (fname, path) not in copied:
                if fname not in sources:
                    sources[fname] = h5py.File(old_xdmf.parent / fname, "r")
                src = sources[fname][path]
                target, k = path, 0
                while target in new_h5 and not (new_h5[target].shape == src.shape
                                                 and np.array_equal(new_h5[target][()], src[()])):
                    target, k = f"/Continued{k}{path}", k + 1
                if target not in new_h5:
                    parent, leaf = target.rsplit("/", 1)
                    sources[fname].copy(src, new_h5.require_group(parent or "/"), name=leaf)
                copied[(fname, path)] = f"{new_h5_name}:{target}"
            return copied[(fname, path)]

        try:
            for collection in old_domain.findall("Grid"):
                if collection.get("CollectionType") != "Temporal":
                    continue
                kept = []
                for grid in collection.findall("Grid"):
                    t = float(grid.find("Time").get("Value"))
                    if not (_at_or_before(t, t_start) and not _at_or_after(t, t_first)):
                        continue
                    grid = copy.deepcopy(grid)
                    for i, child in enumerate(list(grid)):
                        if child.tag in {f"{{{ns}}}include" for ns in compat.XINCLUDE_NAMESPACES}:  # the earlier mesh
                            grid.remove(child)
                            for j, part in enumerate(mesh_parts):
                                grid.insert(i + j, copy.deepcopy(part))
                    for item in grid.iter("DataItem"):
                        if item.get("Format") == "HDF":
                            item.text = relocate(item.text)
                    parts = [e for e in grid if e.tag in ("Topology", "Geometry")]
                    if _mesh_refs(parts) == _mesh_refs(new_mesh_parts):  # the same mesh: point at it again
                        position = list(grid).index(parts[0])
                        for part in parts:
                            grid.remove(part)
                        grid.insert(position, ET.Element(f"{{{xi}}}include", {"xpointer": _MESH_XPOINTER}))
                    kept.append(grid)
                target = next((g for g in new_domain.findall("Grid") if g.get("Name") == collection.get("Name")
                               and g.get("CollectionType") == "Temporal"), None)
                if target is None:
                    target = ET.SubElement(new_domain, "Grid", dict(collection.attrib))
                for i, grid in enumerate(kept):
                    target.insert(i, grid)
        finally:
            for fh in sources.values():
                fh.close()
    _write_xml(tree.getroot(), new_xdmf)


def _join_series(xdmf, name):
    """Join the file's temporal collections (dolfinx writes one per field) into one named ``name``
    whose snapshot at each time holds the mesh and every field written at that time (rank 0).

    One collection is what ``meshio.xdmf.TimeSeriesReader`` reads (it sees only the last one of
    several); ParaView reads either.  The mesh references and the data stay as written.
    """
    tree = ET.parse(xdmf)
    ET.register_namespace("xi", compat.xinclude_namespace(tree.getroot()))
    domain = tree.getroot().find("Domain")
    collections = [g for g in domain.findall("Grid") if g.get("CollectionType") == "Temporal"]
    if not collections:
        return
    steps = []  # (time, snapshot grid), in order of time
    for collection in collections:
        for grid in collection.findall("Grid"):
            t = float(grid.find("Time").get("Value"))
            step = next((g for tt, g in steps if _at_or_after(t, tt) and _at_or_before(t, tt)), None)
            if step is None:
                step = ET.Element("Grid", {"Name": name, "GridType": "Uniform"})
                for child in grid:
                    if child.tag != "Attribute":
                        step.append(copy.deepcopy(child))
                steps.append((t, step))
            step.extend(copy.deepcopy(a) for a in grid.findall("Attribute"))
    position = list(domain).index(collections[0])
    for collection in collections:
        domain.remove(collection)
    joined = ET.Element("Grid", {"Name": name, "GridType": "Collection", "CollectionType": "Temporal"})
    joined.extend(step for _, step in sorted(steps, key=lambda ts: ts[0]))
    domain.insert(position, joined)
    _write_xml(tree.getroot(), xdmf)


_abandoned = []


def _keep_forever(xdmf_file):
    """An XDMF file whose HDF5 close failed (e.g. past a file-size limit) is left in a state in which its
    destructor aborts the process and HDF5's clean-up at MPI_Finalize crashes: never destroy it, and end
    the process (status 2, that of the FileWriteError being raised) before that clean-up runs."""
    _abandoned.append(xdmf_file)
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(xdmf_file))
    if len(_abandoned) == 1:
        atexit.register(_exit_before_hdf5_cleanup)  # after mpi4py's: runs before MPI_Finalize


def _exit_before_hdf5_cleanup():
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(2)


class NetworkXDMF:
    """Network displacement and force density over time, as ``<folder>/<name>.xdmf`` (+ ``.h5``).

    ``t_start``: continue the pair already in ``source`` (default: ``folder``) from this time (see the
    module's notes).
    """

    def __init__(self, network, folder, name="network", system=None, t_start=None, source=None):
        self.network = network
        self.system = system
        self.folder = Path(folder)
        self.name = name
        self.t_start = t_start
        self.times = []
        comm = network.comm
        self._partial = self.folder / f".{name}.partial"
        self._final = self.folder / f"{name}.xdmf"
        self._source = Path(source or folder) / f"{name}.xdmf"
        self._file = None
        self._continues = False
        error = None
        if comm.rank == 0:
            try:
                if t_start is not None and self._source.exists():
                    _check_continuable(self._source)
                    self._continues = True
                shutil.rmtree(self._partial, ignore_errors=True)
                self._partial.mkdir(parents=True)
            except ParameterError as exc:
                error = exc
            except OSError as exc:
                error = write_error(self._final, exc, "output")
        self._continues, error = comm.bcast((self._continues, error), root=0)  # every rank raises, none waits
        if error is not None:
            raise error
        d = network.dim
        self._nbytes = network.n_global * 3 * 8  # one vector field (XDMF pads 2-D vectors to 3)
        cells = network.mesh.topology.index_map(network.mesh.topology.dim).size_global
        self._guarded(self._open, 2 * 8 * (network.n_global * d + cells * (d + 1)))  # geometry and topology
        self._density = fem.Function(network.V, name="force_density")
        self._density_owned = self._density.x.array[: network.n_owned * d].reshape(-1, d)

    def _open(self):
        self._file = XDMFFile(self.network.comm, str(self._partial / f"{self.name}.xdmf"), "w")
        self._file.write_mesh(self.network.mesh)

    def _guarded(self, action, nbytes):
        """Run the collective HDF5 ``action`` if every rank sees room for ``nbytes`` more; any failure on any
        rank removes the pair being written and raises the same error on every rank."""
        comm = self.network.comm
        h5 = self._partial / f"{self.name}.h5"
        code = room_for(h5, nbytes + _MARGIN)
        error = first_error(comm, None if code is None else write_error(self._final.with_suffix(".h5"), code, "output"))
        if error is None:
            with _hdf5_quiet():
                try:
                    action()
                except (RuntimeError, OSError) as exc:
                    code = room_for(h5, nbytes + _MARGIN)
                    error = write_error(self._final.with_suffix(".h5"), exc if code is None else code, "output")
            error = first_error(comm, error)
        if error is not None:
            self._abandon()
            raise error

    def _abandon(self):
        """Close the half-written pair (collective) and remove it; the previous pair stays."""
        fh, self._file = self._file, None
        if fh is not None:
            with _hdf5_quiet():
                try:
                    fh.close()
                except RuntimeError:
                    _keep_forever(fh)
        comm = self.network.comm
        comm.barrier()
        if comm.rank == 0:
            shutil.rmtree(self._partial, ignore_errors=True)

    def write(self, t):
        """One snapshot at time t (collective)."""
        if self._file is None:
            raise ParameterError("output", f"{self._final} is closed; no more snapshots can be written")
        net = self.network
        functions = [net.q]
        if self.system is not None:
            F = self.system.forces_on(self.network)
            np.divide(F, net.dA[:, None], out=self._density_owned)
            self._density.x.scatter_forward()
            functions.append(self._density)

        def action():
            for f in functions:
                self._file.write_function(f, t)

        self._guarded(action, 2 * len(functions) * self._nbytes)
        self.times.append(float(t))

    def close(self):
        """Finish the pair and move it into place (after adding the kept snapshots of an earlier run); its path."""
        if self._file is None:
            return self._final
        comm = self.network.comm

        def action():
            self._file.close()
            self._file = None

        self._guarded(action, 0)
        error = None
        if comm.rank == 0:
            new = self._partial / f"{self.name}.xdmf"
            try:
                ET.parse(new)  # complete before it replaces anything
                if self._continues and self.times:
                    _continue_series(self._source, new, self.t_start, self.times[0])
                _join_series(new, self.name)
                for suffix in (".h5", ".xdmf"):  # the data first, then the file that points at it
                    os.replace(new.with_suffix(suffix), self._final.with_suffix(suffix))
            except FileWriteError as exc:
                error = exc
            except (OSError, ET.ParseError, KeyError, ValueError, AttributeError, StopIteration) as exc:
                error = write_error(self._final, exc, "output")
            shutil.rmtree(self._partial, ignore_errors=True)
        raise_together(comm, error)
        return self._final


def _b64(array):
    raw = np.ascontiguousarray(array).tobytes()
    header = np.array([len(raw)], dtype=np.uint32).tobytes()
    return base64.b64encode(header + raw).decode()


class _Collection:
    """Numbered snapshot files ``<folder>/<name>_NNNN.<ext>`` listed in ``<name>.pvd`` (rank 0 writes).

    Every rank keeps the list of (time, file) entries; ``write`` is collective when a communicator is
    given, and a failed write raises on every rank.  ``t_start``: continue the series in ``source``
    (default: ``folder``; from another folder, the snapshots kept are linked into ``folder``).
    """

    def __init__(self, folder, name, ext, comm=None, t_start=None, source=None):
        self.folder = Path(folder)
        self.source = Path(source or folder)
        self.name = name
        self.ext = ext
        self.comm = comm
        self.rank = 0 if comm is None else comm.rank
        self._pattern = re.compile(re.escape(name) + r"_(\d{4,})(?:_p\d{4,})?\.(?:vti|pvti|vtp|vtu)")
        self._written = {}  # index -> the files this run wrote for it
        self._tidy = True  # the folder may hold an earlier run's snapshots: look at the first write
        entries, error = [], None
        if self.rank == 0:
            try:
                entries = self._adopt(self._previous(t_start))
            except ParameterError as exc:
                error = exc
        if comm is not None and comm.size > 1:
            entries, error = comm.bcast((entries, error), root=0)
        if error is not None:
            raise error
        self.entries = entries

    def _adopt(self, entries):
        """Rank 0: the kept ``entries`` as this series lists them (a subclass may write them again)."""
        return entries

    def _previous(self, t_start):
        """The entries of the series already in the source folder at times <= t_start (none without
        t_start); from another folder, their files are linked into this one."""
        pvd = self.source / f"{self.name}.pvd"
        if t_start is None or not pvd.exists():
            return []
        try:
            entries = [(float(d.get("timestep")), d.get("file")) for d in ET.parse(pvd).getroot().iter("DataSet")]
        except (OSError, ET.ParseError, TypeError, ValueError) as exc:
            raise ParameterError("output", f"cannot continue the series in {pvd} ({exc}); move it away or write to "
                                 "another folder") from None
        entries = [(t, f) for t, f in entries if _at_or_before(t, t_start) and f]
        return entries if self.source == self.folder else self._link(entries)

    def _link(self, entries):
        """Link (or copy) the files of kept ``entries`` of the source folder, with their pieces, into the
        folder; the entries whose file is there."""
        pieces = {}  # snapshot index -> its files in the source folder
        for path in self.source.iterdir():
            m = self._pattern.fullmatch(path.name)
            if m is not None:
                pieces.setdefault(int(m.group(1)), []).append(path.name)
        kept = []
        for t, fname in entries:
            m = self._pattern.fullmatch(fname)
            names = [fname] if m is None else sorted(pieces.get(int(m.group(1)), []))
            if fname not in names or not (self.source / fname).is_file():
                continue  # listed, but not there: not kept
            for name in names:
                try:
                    try:
                        os.link(self.source / name, self.folder / name)  # no copy: the same file
                    except FileExistsError:
                        pass
                    except OSError:  # a file system without hard links
                        shutil.copy2(self.source / name, self.folder / name)
                except OSError as exc:
                    raise write_error(self.folder / name, exc, "output") from None
            if m is not None:
                self._written[int(m.group(1))] = set(names)
            kept.append((t, fname))
        return kept

    def _fname(self, index):
        return f"{self.name}_{index:04d}.{self.ext}"

    def _begin(self, t):
        """Drop the entries at time t or after (a restart writes the state it starts from again); the new index."""
        keep = [e for e in self.entries if not _at_or_after(e[0], t)]
        if len(keep) != len(self.entries):
            self._tidy = True
        self.entries = keep
        return len(keep)

    def _add(self, t, index, xml, pieces=()):
        """Rank 0: write snapshot ``index`` and the collection listing it; remove files no entry names."""
        fname = self._fname(index)
        save_bytes_atomic(self.folder / fname, xml.encode(), "output", create=False)
        entries = self.entries + [(float(t), fname)]
        items = "\n".join(f'<DataSet timestep="{tt!r}" part="0" file={quoteattr(f)}/>' for tt, f in entries)
        pvd = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
               f"{items}\n</Collection>\n</VTKFile>\n")
        save_bytes_atomic(self.folder / f"{self.name}.pvd", pvd.encode(), "output", create=False)
        self.entries = entries
        self._written[index] = {fname, *pieces}
        if self._tidy:
            self._tidy = False
            self._remove_stale()
        return self.folder / fname

    def _remove_stale(self):
        """Remove the snapshots of this series that the collection no longer lists (an earlier, longer run's;
        those after a restart time; pieces of more ranks), once the collection without them is written."""
        listed = {int(self._pattern.fullmatch(f).group(1)) for _, f in self.entries if self._pattern.fullmatch(f)}
        for path in self.folder.iterdir():
            m = self._pattern.fullmatch(path.name)
            if m is None:
                continue
            index = int(m.group(1))
            if index not in listed or (index in self._written and path.name not in self._written[index]):
                try:
                    path.unlink()
                except OSError:
                    pass

    def _end(self, t, index, error):
        """After a snapshot: raise rank 0's (or any rank's) error everywhere; the other ranks record the entry."""
        raise_together(self.comm, error)
        if self.rank != 0:
            self.entries.append((float(t), self._fname(index)))

    def _write_root(self, t, make_xml):
        """One snapshot written by rank 0 (collective with a communicator)."""
        index = self._begin(t)
        path = error = None
        if self.rank == 0:
            try:
                path = self._add(t, index, make_xml())
            except FileWriteError as exc:
                error = exc
        self._end(t, index, error)
        return path


class GridVTK(_Collection):
    """Eulerian velocity (and pressure) snapshots as ``<folder>/<name>_NNNN.vti`` and ``<name>.pvd``.

    With a distributed grid (``local_slice``: this rank's block, an x-slab or an x–y pencil, from
    ``FluidCoupling.local_slice``, on more than one rank) every rank writes its own piece
    ``<name>_NNNN_pRRRR.vti`` (its block and the next ranks' first planes along each cut axis, so
    that ParaView draws the cells between blocks) and rank 0 writes the ``<name>_NNNN.pvti`` that
    lists them; the ``.pvd`` then points at the ``.pvti`` files.  No rank ever holds more than its
    block and those planes.
    """

    def __init__(self, grid, folder, name="fluid", comm=None, local_slice=None, t_start=None, source=None):
        super().__init__(folder, name, "vti", comm, t_start, source)
        self.grid = grid
        N = grid.N
        self.bounds = [(0, N)] * grid.dim
        if local_slice is not None:
            self.bounds = [(int(s.start), int(s.stop)) for s in local_slice]
        self.pieces = any(b != (0, N) for b in self.bounds)
        if self.pieces:
            self.ext = "pvti"
            blocks = self.comm.allgather(tuple(self.bounds))
            self.cut = [a for a in range(grid.dim) if any(bl[a] != (0, N) for bl in blocks)]
            self.neighbours = {}  # cut axis → (the rank before me, the rank after me) along it

            def beside(a, end, plane):  # the rank whose block's start (end 0) or stop (1) is plane along a
                return next(r for r, bl in enumerate(blocks) if bl[a][end] % N == plane
                            and all(bl[b] == self.bounds[b] for b in range(grid.dim) if b != a))

            for a in self.cut:
                lo, hi = self.bounds[a]
                self.neighbours[a] = (beside(a, 1, lo), beside(a, 0, hi % N))

    def _image(self, fields, ranges):
        """The XML of one ImageData file holding ``fields`` (name → array [c, i, j(, k)] or [i, j(, k)]) on
        the node ranges ``ranges`` (first, last) along each axis."""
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
        whole = self._extent([(0, N - 1)] * d)
        piece = self._extent(ranges)
        return ('<?xml version="1.0"?>\n<VTKFile type="ImageData" version="0.1" byte_order="LittleEndian" '
                'header_type="UInt32">\n'
                f'<ImageData WholeExtent="{whole}" Origin="0 0 0" Spacing="{self._spacing()}">\n'
                f'<Piece Extent="{piece}">\n<PointData Vectors="velocity">\n' + "\n".join(arrays) +
                "\n</PointData>\n</Piece>\n</ImageData>\n</VTKFile>\n")

    def _extent(self, ranges):
        return " ".join(f"{a} {b}" for a, b in ranges) + (" 0 0" if self.grid.dim == 2 else "")

    def _spacing(self):
        g = self.grid
        return " ".join([repr(g.h)] * g.dim) + (" 1" if g.dim == 2 else "")

    def write(self, t, u, p=None):
        """Write one snapshot (collective with a distributed grid: u, p are then this rank's blocks)."""
        fields = {"velocity": u} if p is None else {"velocity": u, "pressure": p}
        if not self.pieces:
            return self._write_root(t, lambda: self._image(fields, [(0, self.grid.N - 1)] * self.grid.dim))
        return self._write_pieces(t, fields)

    def _write_pieces(self, t, fields):
        comm, N, d = self.comm, self.grid.N, self.grid.dim
        extended = {}
        for name, a in fields.items():
            # my block and the next block's first plane along each cut axis (not across the seam), the last
            # cut axis first, so that the corner comes with the next block's planes along the first
            shift = 1 if a.ndim == d + 1 else 0
            for axis in reversed(self.cut):
                before, after = self.neighbours[axis]
                first = np.ascontiguousarray(np.take(a, [0], axis=axis + shift))
                received = np.empty_like(first)
                comm.Sendrecv(first, dest=before, sendtag=21, recvbuf=received, source=after, recvtag=21)
                if self.bounds[axis][1] < N:
                    a = np.concatenate([a, received], axis=axis + shift)
            extended[name] = a
        ranges = [(lo, hi if hi < N else N - 1) for lo, hi in self.bounds]
        index = self._begin(t)
        piece = f"{self.name}_{index:04d}_p{comm.rank:04d}.vti"
        error = None
        try:
            save_bytes_atomic(self.folder / piece, self._image(extended, ranges).encode(), "output",
                              create=False)
        except FileWriteError as exc:
            error = exc
        raise_together(comm, error)
        extents = comm.gather((ranges, piece), root=0)
        if self.rank != 0:
            self._end(t, index, None)
            return None
        point = "".join(f'<PDataArray type="Float64" Name="{name}"'
                        + (' NumberOfComponents="3"' if a.ndim == self.grid.dim + 1 else "") + "/>\n"
                        for name, a in fields.items())
        listing = "".join(f'<Piece Extent="{self._extent(r)}" Source={quoteattr(f)}/>\n' for r, f in extents)
        xml = ('<?xml version="1.0"?>\n<VTKFile type="PImageData" version="0.1" byte_order="LittleEndian" '
               'header_type="UInt32">\n'
               f'<PImageData WholeExtent="{self._extent([(0, N - 1)] * d)}" GhostLevel="0" Origin="0 0 0" '
               f'Spacing="{self._spacing()}">\n<PPointData Vectors="velocity">\n{point}</PPointData>\n'
               f"{listing}</PImageData>\n</VTKFile>\n")
        path = error = None
        try:
            path = self._add(t, index, xml, pieces=[f for _, f in extents])
        except FileWriteError as exc:
            error = exc
        self._end(t, index, error)
        return path


class CurveVTK(_Collection):
    """A closed curve over time as VTK UnstructuredGrid files: ``<folder>/<name>_NNNN.vtu`` and ``<name>.pvd``.

    Each snapshot holds the points (z = 0 in 2-D), one line cell per segment (the last back to the
    first point: meshio's "line" cells, which ``meshio.read`` opens) and a ``stretch`` point field
    |∂X/∂s| (the mean length ratio of the two segments at the point), so that the membrane's
    stretching over a bleb can be coloured in ParaView.
    """

    def __init__(self, curve, folder, name, comm=None, t_start=None, source=None):
        super().__init__(folder, name, "vtu", comm, t_start, source)
        self.curve = curve
        self._seg0 = np.linalg.norm(np.roll(curve.s, -1, axis=0) - curve.s, axis=1)

    def write(self, t):
        """One snapshot (collective with a communicator; rank 0 writes)."""
        return self._write_root(t, self._polyline)

    def _polyline(self):
        X = np.asarray(self.curve.X, dtype=np.float64)
        ratio = np.linalg.norm(np.roll(X, -1, axis=0) - X, axis=1) / self._seg0
        stretch = 0.5 * (ratio + np.roll(ratio, 1))
        return _closed_polyline(X, stretch)

    def _adopt(self, entries):
        """Rank 0: the kept snapshots of a series written before curves were ``.vtu`` files (``.vtp``
        polylines) written again as ``.vtu``: ParaView's PVDReader reads no series whose data type changes
        from one snapshot to the next.  The ``.vtp`` files go once the collection without them is written."""
        adopted = []
        for t, fname in entries:
            if fname.endswith(".vtp"):
                points, stretch, _ = read_vtp(self.folder / fname)
                fname = fname[:-4] + ".vtu"
                save_bytes_atomic(self.folder / fname, _closed_polyline(points, stretch).encode(), "output",
                                  create=False)
                self._written[int(self._pattern.fullmatch(fname).group(1))] = {fname}
            adopted.append((t, fname))
        return adopted


def _closed_polyline(points, stretch):
    """The XML of a closed curve's ``.vtu``: its points, one line cell per segment, the last back to the first."""
    ring = np.arange(len(points), dtype=np.int64)
    return _unstructured_grid(points, np.stack([ring, np.roll(ring, -1)], axis=1), _VTK_LINE, {"stretch": stretch})


_VTK_LINE = 3
_VTK_CELL_TYPES = {3: 5, 4: 10}  # nodes per cell -> VTK_TRIANGLE, VTK_TETRA


def _padded(a):
    """Points or vectors (n, d) as (n, 3), z = 0 in 2-D (what VTK stores)."""
    a = np.asarray(a, dtype=np.float64)
    return np.hstack([a, np.zeros((len(a), 3 - a.shape[1]))])


def _unstructured_grid(points, cells, cell_type, fields):
    """The XML of one VTK UnstructuredGrid file: ``points`` (n, d), ``cells`` (nc, k) of one VTK cell type,
    point ``fields`` (name → (n,) scalars or (n, d) vectors); the first vector (or scalar) field is the
    active one."""
    n, (nc, k) = len(points), cells.shape
    arrays, active = [], {}
    for name, a in fields.items():
        if np.ndim(a) == 2:
            active.setdefault("Vectors", name)
            arrays.append(f'<DataArray type="Float64" Name="{name}" NumberOfComponents="3" format="binary">'
                          f"{_b64(_padded(a))}</DataArray>")
        else:
            active.setdefault("Scalars", name)
            arrays.append(f'<DataArray type="Float64" Name="{name}" format="binary">'
                          f"{_b64(np.asarray(a, dtype=np.float64))}</DataArray>")
    attributes = "".join(f" {kind}={quoteattr(name)}" for kind, name in active.items())
    offsets = np.arange(k, k * nc + 1, k, dtype=np.int64)
    types = np.full(nc, cell_type, dtype=np.uint8)
    return ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian" '
            'header_type="UInt32">\n<UnstructuredGrid>\n'
            f'<Piece NumberOfPoints="{n}" NumberOfCells="{nc}">\n'
            f'<PointData{attributes}>\n' + "\n".join(arrays) + "\n</PointData>\n"
            f'<Points><DataArray type="Float64" NumberOfComponents="3" format="binary">{_b64(_padded(points))}'
            "</DataArray></Points>\n"
            f'<Cells><DataArray type="Int64" Name="connectivity" format="binary">{_b64(cells)}</DataArray>\n'
            f'<DataArray type="Int64" Name="offsets" format="binary">{_b64(offsets)}</DataArray>\n'
            f'<DataArray type="UInt8" Name="types" format="binary">{_b64(types)}</DataArray></Cells>\n'
            "</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")


class NetworkVTU(_Collection):
    """A network over time as VTK UnstructuredGrid files: ``<folder>/<name>_NNNN.vtu`` and ``<name>.pvd``.

    Each snapshot holds the mesh at its reference positions (z = 0 in 2-D), the ``displacement`` q
    and, with a ``system``, the ``force_density`` F = F̃/dA, the fields of :class:`NetworkXDMF`
    (in ParaView: "Warp By Vector" with ``displacement``).  The network is gathered on rank 0, every
    node once in input-mesh order, and rank 0 writes (``write`` is collective).  ``meshio.read``
    opens each ``.vtu``.
    """

    def __init__(self, network, folder, name="network", system=None, t_start=None, source=None):
        super().__init__(folder, name, "vtu", network.comm, t_start, source)
        self.network = network
        self.system = system
        ids = network.gather(network.global_ids)  # sorted, on rank 0
        cells = network.comm.gather(network.global_ids_local[network.cells], root=0)
        self._points = network.gather(network.s)
        if self.rank == 0:
            cells = np.concatenate(cells)
            self._cells = np.searchsorted(ids, cells).astype(np.int64)
            self._cell_type = _VTK_CELL_TYPES[cells.shape[1]]

    def write(self, t):
        """One snapshot at time t (collective)."""
        net = self.network
        fields = {"displacement": net.gather(net.q_owned)}
        if self.system is not None:
            fields["force_density"] = net.gather(self.system.forces_on(net) / net.dA[:, None])
        return self._write_root(t, lambda: self._grid(fields))

    def _grid(self, fields):
        return _unstructured_grid(self._points, self._cells, self._cell_type, fields)


def _staging_folder(folder):
    """Rank 0: make ``<folder>/unfinished-<date>-<time>`` (a suffix if a kept one has that name); its path."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        staging = folder / (f"{UNFINISHED}{stamp}" + (f"-{k}" if k > 1 else ""))
        try:
            staging.mkdir()
            return staging
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "too many unfinished series", str(folder))


class ParaViewOutput:
    """A system's ParaView files in ``folder``: ``<name>.xdmf`` (+ ``.h5``) and ``<name>.pvd`` (``.vtu``
    files) for each network of ``structures`` (name → structure), ``<name>.pvd`` (``.vtu`` files) for
    each curve, and ``fluid.pvd`` (``.vti`` files) for the grid's velocity and pressure if the system
    has a fluid.

    With ``force_density`` the networks' files also hold their force density F = F̃/dA.  ``write``
    is collective.  Every file is written into ``staging``, a folder ``unfinished-<date>-<time>`` in
    ``folder``; ``close()`` moves them into ``folder`` (this run's series then replaces the one there)
    and returns the networks' XDMF paths.  ``close(complete=False)`` (a run that failed or was
    stopped; also on leaving a ``with`` block by an exception) leaves the series in ``folder``
    untouched and this run's in ``staging``, complete and readable, and says so in one line (a run
    that wrote no snapshot leaves nothing).  ``t_start``: the time a restarted run starts from, to
    continue the series in ``source`` (default ``folder``; an unfinished series of the run restarted
    from may be continued, and is removed once its continuation ends well): its snapshots up to
    ``t_start`` are kept.
    """

    def __init__(self, system, structures, folder, force_density=False, t_start=None, source=None):
        comm = system.comm
        fluid = system.fluid
        self.system = system
        self.folder = Path(folder)
        self.source = Path(source) if source is not None else self.folder
        self.snapshots = 0  # complete snapshots this run wrote
        self._t = None  # the time of the last one
        self._closed = None  # the networks' paths once closed
        staging = error = None
        if comm.rank == 0:
            try:
                staging = _staging_folder(self.folder)
            except OSError as exc:
                error = write_error(self.folder, exc, "output")
        staging, error = comm.bcast((staging, error), root=0)
        if error is not None:
            raise error
        self.staging = staging
        density = system if force_density else None
        try:
            self.networks = [NetworkXDMF(s, staging, name, system=density, t_start=t_start, source=self.source)
                             for name, s in structures.items() if isinstance(s, Network)]
            self.series = [CurveVTK(s, staging, name, comm, t_start, self.source) for name, s in structures.items()
                           if isinstance(s, Curve)]  # the .pvd collections: the curves', then the networks' .vtu
            self.series += [NetworkVTU(s, staging, name, system=density, t_start=t_start, source=self.source)
                            for name, s in structures.items() if isinstance(s, Network)]
            if fluid is not None:
                self.series.append(GridVTK(fluid.grid, staging, "fluid", comm, fluid.local_slice, t_start, self.source))
        except BaseException:
            self._discard()
            raise

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        self.close(complete=kind is None)

    def write(self, t, fields=None):
        """One snapshot at time t; ``fields``: the grid's (u, p) if already computed, else they are solved for."""
        try:
            for w in self.networks + self.series:
                if isinstance(w, GridVTK):
                    u, p = self.system.pressure() if fields is None else fields
                    w.write(t, u, p)
                else:
                    w.write(t)
        except FileWriteError:  # raised on every rank together: no network pair is left half-written
            for w in self.networks:
                w._abandon()
            raise
        self.snapshots += 1
        self._t = t

    def close(self, complete=True):
        """Finish the series: into ``folder`` (``complete``), or kept in ``staging``; the networks' XDMF paths
        (collective; a second call does nothing)."""
        if self._closed is not None:
            return self._closed
        self._closed = [self.folder / f"{w.name}.xdmf" for w in self.networks]
        if not complete:
            self._keep()
            return self._closed
        try:
            for w in self.networks:
                w.close()  # into staging, with the kept snapshots of the series continued
        except BaseException:
            self._keep()
            raise
        comm = self.system.comm
        error = None
        if comm.rank == 0:
            try:
                self._commit()
            except OSError as exc:
                error = write_error(self.folder, exc, "output")
        raise_together(comm, error)
        return self._closed

    def _commit(self):
        """Rank 0: move the staged files into the folder (the snapshots, then the files that list them),
        remove the earlier series' files this one does not list, and the staging folder."""
        files = sorted((p for p in self.staging.iterdir() if p.is_file()), key=lambda p: p.suffix in (".pvd", ".xdmf"))
        for path in files:
            os.replace(path, self.folder / path.name)
        for w in self.series:
            w.folder = self.folder
            w._remove_stale()
        shutil.rmtree(self.staging, ignore_errors=True)
        if self.source != self.folder and self.source.name.startswith(UNFINISHED):  # continued: this replaces it
            shutil.rmtree(self.source, ignore_errors=True)

    def _keep(self):
        """Leave this run's series in the staging folder, readable (collective); say where, or remove it
        if it holds no snapshot of this run."""
        for w in self.networks:
            try:
                w.close()
            except ParameterError:  # a full disk: the pair is removed, on every rank together
                pass
        if self.system.comm.rank != 0:
            return
        if not self.snapshots:
            self._discard()
            return
        n = self.snapshots
        print(f"output: this run's ParaView files ({n} snapshot{'s' if n > 1 else ''}, the last at t = {self._t:.6g}) "
              f"are kept in {self.staging}; the series in {self.folder} is as it was", flush=True)

    def _discard(self):
        if self.system.comm.rank == 0:
            shutil.rmtree(self.staging, ignore_errors=True)
