"""A directory of sweep results that survives a kill at any moment.

Layout of a store ``DIR``:

* ``DIR/<point>.parquet``: one file per finished horizon/parameter point, the dense coefficient
  arrays ``X``, ``U`` as a long table ``array, k, index, basis, value`` plus, in the Parquet
  key-value metadata, the point's problem spec, status, cost and solver statistics;
* ``DIR/manifest.json``: the finished points (file, status, time finished), the problem's
  ``spec_hash``, the method and the stochtp version, and (key ``problem``) the plain spec of the
  sweep's base problem, grid parameters not applied (``null`` for a sweep of a function
  ``make_problem``), so that :func:`~stochtp.load_sweep` rebuilds it.

Every file is written to a temporary file in ``DIR``, flushed and ``fsync``-ed, then moved into
place with :func:`os.replace` (atomic on POSIX), and the manifest is rewritten the same way only
after the point's file is in place.  A point counts as finished only when the manifest lists it, so
a half-written file (a ``.tmp-*`` left by a kill, or a file the manifest does not list) is never
read as a result.  Results are Parquet and JSON only, never pickle.

A failed point is listed too, without a file: its manifest entry holds ``ok: false``, the
``error`` class (``InfeasibleError``, ``SolveError``, ...), the solver's ``status``, the
``message``, the ``iterations`` (``null`` when unknown), the solver ``runs`` of the call that failed
(:meth:`stochtp.Attempt.as_dict` of each) and the number of ``attempts`` at the point.  A solved point's
solver statistics hold its runs the same way (``stats.attempts``, plain dicts).

Files are created with the permissions of an ordinary file, ``0o666`` less the process umask.
"""

from __future__ import annotations

import json
import os
import tempfile

try:
    import fcntl
except ImportError:  # not POSIX: no writer lock
    fcntl = None
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .errors import ProblemError
from .version import version

__all__ = ["ResultStore", "StoreError", "atomic_write_bytes", "STORE_FORMAT"]

#: Name and version of the layout written here.
STORE_FORMAT = {"name": "stochtp-sweep-store", "version": 1}
MANIFEST = "manifest.json"
LOCK = "writer.lock"
_META_KEY = b"stochtp"


class StoreError(ProblemError):
    """A store that cannot be used for this sweep: other problem, other version, damaged files."""


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask() -> int:
    """The process umask, read without changing it where the platform allows (Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: the only portable way is to set it and put it back
    os.umask(mask)
    return mask


def _chmod_like_open(fd: int, path: str) -> None:
    """Give a file the mode ``open()`` would have created it with: ``0o666`` less the umask."""
    mode = 0o666 & ~_umask()
    if hasattr(os, "fchmod"):
        os.fchmod(fd, mode)
    else:
        os.chmod(path, mode)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temp file in the same directory, fsync, ``os.replace``.

    A reader sees the old content or the new one, never a part of it.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from stochtp.store import atomic_write_bytes
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "summary.csv"
    >>> atomic_write_bytes(p, "N,cost".encode())
    >>> p.read_text().splitlines()[0]
    'N,cost'
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=path.suffix)
    try:
        _chmod_like_open(fd, tmp)  # mkstemp makes 0600; the result is an ordinary file
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def _table(X: np.ndarray, U: np.ndarray, meta: dict) -> pa.Table:
    parts = []
    for name, C in (("X", X), ("U", U)):
        k, i, b = np.indices(C.shape).reshape(3, -1)
        parts.append(pd.DataFrame({"array": name, "k": k.astype(np.int32), "index": i.astype(np.int32),
                                   "basis": b.astype(np.int32), "value": C.ravel()}))
    frame = pd.concat(parts, ignore_index=True)
    table = pa.Table.from_pandas(frame, preserve_index=False)
    return table.replace_schema_metadata({_META_KEY: json.dumps(meta, sort_keys=True).encode()})


def _arrays(table: pa.Table, shapes: dict) -> tuple[np.ndarray, np.ndarray]:
    frame = table.to_pandas()
    out = []
    for name in ("X", "U"):
        shape = tuple(shapes[name])
        part = frame[frame["array"] == name]
        C = np.zeros(shape)
        if len(part) != int(np.prod(shape)):
            raise StoreError(f"array {name}: expected {int(np.prod(shape))} entries, found {len(part)}")
        C[part["k"].to_numpy(), part["index"].to_numpy(), part["basis"].to_numpy()] = part["value"].to_numpy()
        out.append(C)
    return out[0], out[1]


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


class ResultStore:
    """The results directory of one sweep (see the module docstring for the layout).

    Parameters
    ----------
    path : str or Path
        The directory (created if missing).
    identity : dict
        What a result depends on besides its point: ``spec_hash`` of the problem (the base problem
        of a grid), the ``method`` and the solver options.  A store written with another identity,
        or by another stochtp version, is refused with a :class:`StoreError`.
    problem : dict, optional
        The plain spec of the base problem (:meth:`StochasticLQ.to_spec`), kept in the manifest
        (:attr:`problem_spec`); it is added to a store that lacks it.

    Examples
    --------
    >>> import tempfile, stochtp as st
    >>> from stochtp.store import ResultStore
    >>> store = ResultStore(tempfile.mkdtemp(), {"spec_hash": "0123456789abcdef", "method": "auto"})
    >>> store.finished
    {}
    """

    def __init__(self, path: str | Path, identity: dict[str, Any], *, problem: dict | None = None):
        if not isinstance(identity, dict):
            raise ProblemError(f"identity: expected a dict, got {type(identity).__name__}")
        if problem is not None and not isinstance(problem, dict):
            raise ProblemError(f"problem: expected a plain problem spec (dict), got {type(problem).__name__}")
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise StoreError(f"store: {self.path} exists and is not a directory")
        self.path.mkdir(parents=True, exist_ok=True)
        self.identity = json.loads(json.dumps(identity, sort_keys=True, default=_json_default))
        self.manifest_path = self.path / MANIFEST
        self._lock = None
        self._acquire()
        try:
            spec = None if problem is None else json.loads(json.dumps(problem, default=_json_default))
            if self.manifest_path.exists():
                self.manifest = self._read_manifest()
                self._check_identity()
                if spec is not None and self.manifest.get("problem") is None:
                    self.manifest["problem"] = spec
                    self._write_manifest()
            else:
                self.manifest = {"format": STORE_FORMAT, "stochtp_version": version(),
                                 "identity": self.identity, "created": _now(), "points": {}, "problem": spec}
                self._write_manifest()
            for tmp in self.path.glob(".tmp-*"):  # left by a kill mid-write: never a result
                tmp.unlink(missing_ok=True)
        except BaseException:
            self.close()
            raise

    # -- one writer at a time ----------------------------------------------------------------
    def _acquire(self) -> None:
        """Take the store's writer lock (an ``flock``: the kernel drops it when the process dies,
        so a killed sweep never leaves the store locked)."""
        if fcntl is None:
            return
        fh = open(self.path / LOCK, "a+b")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            raise StoreError(f"store {self.path}: another sweep is writing to it right now; wait for it "
                             "or use another directory") from None
        self._lock = fh

    def close(self) -> None:
        """Release the writer lock (the store stays readable)."""
        if getattr(self, "_lock", None) is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        self.close()

    @classmethod
    def existing(cls, path: str | Path) -> ResultStore:
        """Open a store for reading, whatever sweep wrote it (its stochtp version is still checked)."""
        path = Path(path)
        if not (path / MANIFEST).is_file():
            raise StoreError(f"store: {path} has no {MANIFEST} (not a stochtp results directory)")
        self = cls.__new__(cls)
        self._lock = None
        self.path, self.manifest_path = path, path / MANIFEST
        self.manifest = self._read_manifest()
        self.identity = self.manifest.get("identity", {})
        self._check_identity()
        return self

    # -- manifest ----------------------------------------------------------------------------
    def _read_manifest(self) -> dict:
        try:
            manifest = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise StoreError(f"store {self.path}: cannot read {MANIFEST} ({exc})") from None
        if not isinstance(manifest, dict) or manifest.get("format", {}).get("name") != STORE_FORMAT["name"]:
            raise StoreError(f"store {self.path}: {MANIFEST} is not a stochtp sweep store manifest")
        if manifest["format"].get("version") != STORE_FORMAT["version"]:
            raise StoreError(f"store {self.path}: layout version {manifest['format'].get('version')} "
                             f"is not supported (expected {STORE_FORMAT['version']})")
        return manifest

    def _check_identity(self) -> None:
        m = self.manifest
        if m.get("stochtp_version") != version():
            raise StoreError(f"store {self.path} was written by stochtp {m.get('stochtp_version')}, this is "
                             f"{version()}: refusing to mix results (use a new directory)")
        theirs = m.get("identity", {})
        for key in sorted(set(theirs) | set(self.identity)):
            if theirs.get(key) != self.identity.get(key):
                what = "problem spec (spec_hash)" if key == "spec_hash" else key
                raise StoreError(f"store {self.path} holds results of another {what}: {theirs.get(key)!r} "
                                 f"there, {self.identity.get(key)!r} here; refusing to mix results "
                                 "(use a new directory)")

    def _write_manifest(self) -> None:
        data = json.dumps(self.manifest, indent=1, sort_keys=True, default=_json_default).encode()
        atomic_write_bytes(self.manifest_path, data)

    @property
    def problem_spec(self) -> dict | None:
        """The plain spec of the sweep's base problem (``None`` when the store holds none)."""
        return self.manifest.get("problem")

    @property
    def finished(self) -> dict[str, dict]:
        """``point name -> manifest entry`` of every finished point (failures included)."""
        return dict(self.manifest["points"])

    @property
    def failed(self) -> dict[str, dict]:
        """``point name -> manifest entry`` of the finished points that failed (no result file).

        Each entry holds ``error`` (the error class), ``status`` (the solver's), ``message``,
        ``iterations`` (``None`` when unknown), ``runs`` (the solver runs of the call, as dicts) and
        ``attempts`` (how many times the point was solved).
        """
        return {name: entry for name, entry in self.manifest["points"].items() if "file" not in entry}

    # -- points ------------------------------------------------------------------------------
    def write(self, name: str, entry: dict, X: np.ndarray | None = None, U: np.ndarray | None = None,
              meta: dict | None = None) -> None:
        """Record a finished point: its Parquet file first (when ``X``, ``U`` are given), then the
        manifest entry.  ``entry`` holds the plain fields of the point (``N``, params, status, ...)."""
        entry = dict(entry, finished=_now())
        if X is not None:
            meta = dict(meta or {}, shapes={"X": list(X.shape), "U": list(U.shape)},
                        stochtp_version=version())
            sink = pa.BufferOutputStream()
            pq.write_table(_table(X, U, json.loads(json.dumps(meta, default=_json_default))), sink)
            file = f"{name}.parquet"
            atomic_write_bytes(self.path / file, sink.getvalue().to_pybytes())
            entry["file"] = file
        self.manifest["points"][name] = entry
        self._write_manifest()

    def read(self, name: str) -> tuple[dict, np.ndarray | None, np.ndarray | None, dict]:
        """``(entry, X, U, meta)`` of a finished point (``X, U = None`` for a failed one)."""
        if name not in self.manifest["points"]:
            raise StoreError(f"store {self.path}: point {name!r} is not finished")
        entry = self.manifest["points"][name]
        if "file" not in entry:
            return entry, None, None, {}
        file = self.path / entry["file"]
        try:
            table = pq.read_table(file)
        except (OSError, pa.ArrowException) as exc:
            raise StoreError(f"store {self.path}: the result file {entry['file']} of a finished point cannot "
                             f"be read ({exc}); delete the point's entry or use a new directory") from None
        raw = (table.schema.metadata or {}).get(_META_KEY)
        if raw is None:
            raise StoreError(f"store {self.path}: {entry['file']} has no stochtp metadata")
        meta = json.loads(raw)
        if meta.get("stochtp_version") != version():
            raise StoreError(f"store {self.path}: {entry['file']} was written by stochtp "
                             f"{meta.get('stochtp_version')}, this is {version()}")
        X, U = _arrays(table, meta["shapes"])
        return entry, X, U, meta


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")
