"""Reading run files in postprocessing scripts: :class:`RunFile` (h5py only, no PETSc, no MPI).

>>> from pnm_petsc.post.reader import RunFile
>>> with RunFile("runs/out/small.h5") as run:
...     P, PV = run.timeseries["P_inj"], run.timeseries["PV"]
...     snap = run.snapshot("percolation")
...     s, xy = snap["s"], snap.node_xy()

Everything is read lazily: opening a run file reads its ``/config`` attributes only (to
check that it is a run file), snapshots list their attributes only, and each dataset is
read on first access, then kept. Arrays are in the run file's global ``[i, j]`` order
(``i`` along x), whatever the number of ranks that wrote it (README "The run file").

Old and new layouts read alike: contiguous float64 snapshots (files written before
compression) and chunked, compressed float32 ones (``snapshot_precision = "float32"``,
the default since). Floating-point arrays are returned as float64 whatever their stored
precision (a float32 value widens exactly), so code reading them sees one dtype; the
stored one is ``group.dtype(name)`` (``snap.dtype("p")``), and :meth:`RunFile.storage`
describes the layout.
"""

import math
import os
from collections.abc import Mapping

import numpy as np

from ..model.physics import radius_from_contraction

__all__ = ["RunFile", "RunFileError", "Snapshot", "LazyGroup", "reference_node_xy"]

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


class RunFileError(ValueError):
    """A path that is not a readable pnm_petsc run file (missing, not HDF5, truncated, foreign)."""


def _py(value):
    """An HDF5 attribute value as plain Python: numpy scalars to int/float/bool, bytes to str,
    the string "none" (how the writer stores None) to None; arrays stay numpy arrays."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        if value.ndim != 0:
            return value
        value = value[()]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.str_):
        value = str(value)
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, str) and value.strip().lower() == "none":
        return None
    return value


def _attrs(obj):
    return {k: _py(v) for k, v in obj.attrs.items()}


def _filters(ds):
    """A dataset's filters as text: ``"gzip 1 + shuffle"``, ``"none"``."""
    if ds.compression is None:
        return "none"
    level = f" {ds.compression_opts}" if ds.compression_opts is not None else ""
    return f"{ds.compression}{level}" + (" + shuffle" if ds.shuffle else "")


def _read(ds):
    """A whole dataset as numpy; floating point widened to float64 (exact)."""
    value = ds[()]
    if isinstance(value, np.ndarray) and value.dtype.kind == "f" and value.dtype.itemsize < 8:
        value = value.astype(np.float64)
    return value


class LazyGroup(Mapping):
    """Read-only mapping ``name -> numpy array`` over the datasets of one HDF5 group.

    Names are listed without reading anything; each dataset is read on first access and
    cached. Items are also attributes (``net.r0_x`` is ``net["r0_x"]``). A group missing from
    the file (an incomplete run) gives an empty mapping. Floating-point datasets stored in
    float32 are returned as float64 (:meth:`dtype` gives the stored dtype).
    """

    def __init__(self, run, path):
        self._run, self._path = run, path
        self._cache = {}
        self._names = None

    def _group(self):
        f = self._run.h5
        return f[self._path] if self._path in f else None

    def keys(self):
        if self._names is None:
            g = self._group()
            import h5py

            self._names = [] if g is None else [k for k in g
                                                if isinstance(g.get(k), h5py.Dataset)]
        return list(self._names)

    def __iter__(self):
        return iter(self.keys())

    def __len__(self):
        return len(self.keys())

    def __contains__(self, name):
        return name in self.keys()

    def __getitem__(self, name):
        if name not in self._cache:
            if name not in self.keys():
                raise KeyError(f"{self._path}/{name} is not in {self._run.path!r} "
                               f"(it has: {', '.join(self.keys()) or 'nothing'})")
            self._cache[name] = _read(self._run.h5[f"{self._path}/{name}"])
        return self._cache[name]

    def _dataset(self, name):
        if name not in self.keys():
            raise KeyError(f"{self._path}/{name} is not in {self._run.path!r}")
        return self._run.h5[f"{self._path}/{name}"]

    def shape(self, name):
        """Shape of dataset ``name`` (nothing is read)."""
        return self._dataset(name).shape

    def dtype(self, name):
        """The dtype dataset ``name`` is stored in (float32 or float64 for snapshot fields
        since ``snapshot_precision``; items are returned as float64 either way)."""
        return self._dataset(name).dtype

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(str(exc)) from None

    def __repr__(self):
        return f"<{type(self).__name__} {self._path} of {self._run.path!r}: {self.keys()}>"


class Snapshot:
    """One ``/snapshots/<kkkk>`` group: attributes ``t, PV, step, label`` read when the run
    file lists its snapshots, fields read on access (``snap["s"]``, ``snap.fields()``).

    Fields: ``s p trapped (Nx, Ny)``, ``u (Nx+1, Ny+1, 2)``, ``r_x open_x (Nx, Ny+1)``,
    ``r_y open_y (Nx+1, Ny)``, and with deformed pores ``V (Nx, Ny)`` (m^3, model note
    18); ``s p u r_x r_y V`` as float64 whether stored in float32 or
    float64 (:meth:`dtype`), the flags as int8.
    """

    def __init__(self, run, index, name, attrs):
        self.run, self.index, self.name = run, index, name
        self.attrs = attrs
        self.t = attrs.get("t")
        self.PV = attrs.get("PV")
        self.step = attrs.get("step")
        self.label = attrs.get("label")
        self._fields = LazyGroup(run, f"snapshots/{name}")
        self._derived = {}

    @property
    def path(self):
        """HDF5 path of this snapshot's group in the run file."""
        return f"/snapshots/{self.name}"

    @property
    def derived(self):
        """Fields the file does not store but :meth:`__getitem__` derives: ``("r_x",
        "r_y")`` in float32 snapshots (the radii follow from ``u`` and ``r0``), else ()."""
        return tuple(str(self.attrs.get("derived", "") or "").split())

    def keys(self):
        """Names of the fields (nothing is read)."""
        return self._fields.keys() + [k for k in self.derived if k not in self._fields]

    def __getitem__(self, name):
        if name in self.derived and name not in self._fields:
            if name not in self._derived:
                self._derived[name] = self._radius(name[-1])
            return self._derived[name]
        return self._fields[name]

    def __contains__(self, name):
        return name in self.keys()

    def fields(self):
        """Every field of the snapshot, ``name -> array`` (reads those not read yet)."""
        return {k: self[k] for k in self.keys()}

    def dtype(self, name):
        """The stored dtype of field ``name`` (float32 or float64 for ``s p u r_x r_y``,
        int8 for flags; a derived radius: that of ``u``); :meth:`__getitem__` returns
        floating fields as float64."""
        if name in self.derived and name not in self._fields:
            return self._fields.dtype("u")
        return self._fields.dtype(name)

    def _radius(self, axis):
        """Throat radii of the x- or y-edges from ``u`` and ``r0``, as the solver has them:
        the springs' contractions (outer nodes fixed at exactly 0) through MODEL.md's Eq. 6.
        """
        cfg = self.run.config
        a, h0 = float(cfg["a"]), float(cfg["h0"])
        u = np.array(self["u"], dtype=np.float64)
        u[[0, -1], :, :] = 0.0
        u[:, [0, -1], :] = 0.0
        if axis == "x":
            h = h0 - (u[1:, :, 0] - u[:-1, :, 0])
        else:
            h = h0 - (u[:, 1:, 1] - u[:, :-1, 1])
        return radius_from_contraction(self.run.network[f"r0_{axis}"], h, h0, a)

    def node_xy(self, a=None):
        """Deformed node coordinates ``(Nx+1, Ny+1, 2)``: reference ``(2a i, 2a j)`` plus ``u``.

        ``a`` is the particle radius (m); default: the run's ``config["a"]``.
        """
        if a is None:
            a = self.run.config["a"]
        u = self["u"]
        return reference_node_xy(u.shape[0] - 1, u.shape[1] - 1, a) + u

    def __repr__(self):
        return (f"Snapshot({self.index}, label={self.label!r}, step={self.step}, "
                f"t={self.t!r}, PV={self.PV!r})")


def reference_node_xy(Nx, Ny, a):
    """Reference node coordinates ``(Nx+1, Ny+1, 2)``: node ``(i, j)`` at ``(2a i, 2a j)``."""
    i, j = np.meshgrid(np.arange(Nx + 1), np.arange(Ny + 1), indexing="ij")
    return np.stack([2.0 * a * i, 2.0 * a * j], axis=-1)


class RunFile:
    """A pnm_petsc run file opened read-only; a context manager, or call :meth:`close`.

    Raises :class:`RunFileError` if ``path`` is missing, is not an HDF5 file, is a truncated
    HDF5 file, or is an HDF5 file without ``/config`` (not a run file).
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        self._h5 = None
        self._cache = {}
        self._h5 = self._open(self.path)
        import h5py

        try:
            if not isinstance(self._h5.get("config"), h5py.Group):
                raise RunFileError(f"{self.path!r} is an HDF5 file without a /config group "
                                   "(not a pnm_petsc run file)")
            self._cache["config"] = _attrs(self._h5["config"])
        except RunFileError:
            self.close()
            raise
        except (OSError, KeyError, RuntimeError) as exc:
            self.close()
            raise RunFileError(f"{self.path!r}: cannot read /config ({exc}): damaged run "
                               "file?") from None

    @staticmethod
    def _open(path):
        if not os.path.exists(path):
            raise RunFileError(f"{path!r}: no such run file")
        if os.path.isdir(path):
            raise RunFileError(f"{path!r} is a directory, not a run file")
        try:
            with open(path, "rb") as fh:
                head = fh.read(len(_HDF5_SIGNATURE))
        except OSError as exc:
            raise RunFileError(f"{path!r}: cannot read ({exc.strerror or exc})") from None
        if head != _HDF5_SIGNATURE and _HDF5_SIGNATURE.startswith(head) and head:
            raise RunFileError(f"{path!r} is a truncated HDF5 file ({len(head)} bytes)")
        if head != _HDF5_SIGNATURE:
            # HDF5 also looks at offsets 512, 1024, ... (user block); run files have none.
            raise RunFileError(f"{path!r} is not an HDF5 file (no HDF5 signature)")
        import h5py

        try:
            return h5py.File(path, "r")
        except OSError as exc:
            msg = str(exc)
            if "lock" in msg.lower():
                # Being written (a .partial file of a live run): read without the lock.
                try:
                    return h5py.File(path, "r", locking=False)
                except (OSError, TypeError) as exc2:
                    msg = str(exc2)
            what = "truncated" if "truncated" in msg else "unreadable"
            raise RunFileError(f"{path!r} is a {what} HDF5 file ({msg})") from None

    # ------------------------------------------------------------------ file handling
    @property
    def h5(self):
        """The open :class:`h5py.File` (for anything this class does not cover)."""
        if self._h5 is None:
            raise RunFileError(f"{self.path!r} is closed")
        return self._h5

    def close(self):
        """Close the file (arrays already read stay valid)."""
        if self._h5 is not None:
            self._h5.close()
            self._h5 = None

    @property
    def closed(self):
        return self._h5 is None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def __repr__(self):
        state = "closed" if self.closed else self.status
        return f"<RunFile {self.path!r} {self.Nx} x {self.Ny}, {state}>"

    def _cached(self, key, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def _attrs_of(self, name):
        f = self.h5
        return _attrs(f[name]) if name in f else {}

    # ------------------------------------------------------------------ attributes
    @property
    def config(self):
        """``/config`` attributes as a dict (Python scalars; ``"none"`` as None)."""
        return self._cache["config"]

    @property
    def summary(self):
        """``/summary`` attributes as a dict; ``{}`` for an incomplete run."""
        return self._cached("summary", lambda: self._attrs_of("summary"))

    @property
    def provenance(self):
        """``/provenance`` attributes as a dict; ``{}`` if the file has none."""
        return self._cached("provenance", lambda: self._attrs_of("provenance"))

    @property
    def Nx(self):
        return self.config.get("Nx")

    @property
    def Ny(self):
        return self.config.get("Ny")

    @property
    def status(self):
        """``'complete'`` or ``'failed'`` (from ``/summary``), ``'incomplete'`` without it
        (a ``.partial`` file: a run still going, or one that died)."""
        if "summary" not in self.h5:
            return "incomplete"
        return self.summary.get("status") or "incomplete"

    # ------------------------------------------------------------------ arrays
    @property
    def timeseries(self):
        """Lazy mapping ``name -> (steps,)`` array of ``/timeseries`` (empty if absent)."""
        return self._cached("timeseries", lambda: LazyGroup(self, "timeseries"))

    @property
    def haines(self):
        """``/haines`` as a dict ``{step, t, P_before, P_after, drop} -> (n,)`` array."""
        return self._cached("haines", lambda: dict(LazyGroup(self, "haines")))

    @property
    def network(self):
        """Lazy ``/network``: ``r0_x (Nx, Ny+1)``, ``r0_y (Nx+1, Ny)``, ``inlet (Nx, Ny)``;
        items and attributes (``run.network.r0_x`` or ``run.network["r0_x"]``)."""
        return self._cached("network", lambda: LazyGroup(self, "network"))

    @property
    def t_invaded(self):
        """``/pores/t_invaded (Nx, Ny)`` (``inf``: never; 0: inlet); None if absent."""
        def read():
            f = self.h5
            return _read(f["pores/t_invaded"]) if "pores/t_invaded" in f else None
        return self._cached("t_invaded", read)

    def storage(self):
        """How the snapshots are stored: a dict (nothing is read but metadata).

        Keys: ``precision`` (dtype name of the floating-point snapshot fields, ``"mixed"``
        if they differ, e.g. after a restart of an older file; None without snapshots),
        ``compression`` (``"gzip 1 + shuffle"``, ``"none"`` for the contiguous layout of
        older files, ``"mixed"``), ``chunks`` (of the first snapshot's ``p``, None if
        contiguous), ``snapshot_bytes`` (mean bytes a snapshot takes on disk) and
        ``file_bytes``.
        """
        import h5py

        precisions, filters, sizes, chunks = set(), set(), [], None
        for snap in self.snapshots:
            g = self.h5[snap.path]
            total = 0
            for k in g:
                ds = g[k]
                if not isinstance(ds, h5py.Dataset):
                    continue
                total += ds.id.get_storage_size()
                if ds.dtype.kind == "f":
                    precisions.add(ds.dtype.name)
                    filters.add(_filters(ds))
                    if chunks is None and k == "p":
                        chunks = ds.chunks
            sizes.append(total)

        def one(values, none):
            return none if not values else values.pop() if len(values) == 1 else "mixed"

        return dict(precision=one(precisions, None), compression=one(filters, None),
                    chunks=chunks, snapshot_bytes=int(np.mean(sizes)) if sizes else 0,
                    file_bytes=os.path.getsize(self.path))

    # ------------------------------------------------------------------ snapshots
    @property
    def snapshots(self):
        """The snapshots in time order (only their attributes are read)."""
        def read():
            f = self.h5
            if "snapshots" not in f:
                return []
            g = f["snapshots"]
            names = sorted(g, key=lambda n: (int(n) if n.isdigit() else math.inf, n))
            return [Snapshot(self, k, n, _attrs(g[n])) for k, n in enumerate(names)]
        return self._cached("snapshots", read)

    def snapshot(self, which):
        """One snapshot by position (``int``, negative counts from the end) or by label
        (``'percolation'``, ``'end'``, ``'pv0.5'``; the first with that label)."""
        snaps = self.snapshots
        if isinstance(which, (int, np.integer)) and not isinstance(which, bool):
            try:
                return snaps[int(which)]
            except IndexError:
                raise IndexError(f"{self.path!r} has {len(snaps)} snapshots, no "
                                 f"snapshot {which}") from None
        for s in snaps:
            if s.label == which:
                return s
        labels = ", ".join(str(s.label) for s in snaps) or "none"
        raise KeyError(f"{self.path!r} has no snapshot labelled {which!r} (labels: {labels})")

