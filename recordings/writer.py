"""Sample-by-sample writer of a dataset store that survives a SIGKILL at any moment (see README.md)."""
from __future__ import annotations

import datetime
import fcntl
import json
import os
import uuid
from pathlib import Path

import numpy as np
import zarr

from recordings import layout
from recordings.specs import ArraySpec
from recordings.versions import software_versions

#: Samples added to every array's capacity when it is full (capacity is trimmed on close).
DEFAULT_GROWTH_SAMPLES = 64


def _utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def json_clean(value, what: str):
    """``value`` as plain JSON types (numpy scalars and arrays converted), or ValueError naming it."""
    def default(o):
        if isinstance(o, (np.generic, np.ndarray)):
            return o.tolist()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"{type(o).__name__} is not JSON serialisable")
    try:
        return json.loads(json.dumps(value, default=default, allow_nan=False))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: cannot be stored as JSON ({e})") from None


def metadata_differences(stored: dict, given: dict) -> list:
    """Where ``given`` metadata differs from ``stored`` (as JSON): dotted names with both values; [] if equal.

    A resumed collection must run with the settings it was started with; this names what changed."""
    given = json_clean(given, "metadata")
    out = []

    def walk(a, b, name):
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                walk(a.get(k), b.get(k), f"{name}.{k}" if name else k)
        elif a != b:
            out.append(f"{name} (stored {a!r}, now {b!r})")

    walk(stored, given, "")
    return out


class DatasetWriter:
    """Append samples (dicts of arrays matching ``spec``) to a zarr v3 store at ``path``.

    Commit protocol: a sample's chunks are written first, then the root attribute ``committed`` is
    raised (zarr's local store replaces each file atomically). After a SIGKILL, ``resume=True``
    continues at index ``committed``: the sample in flight is lost and overwritten, none duplicated.
    """

    def __init__(self, path, spec: dict, metadata: dict, *, kind: str, resume: bool = False,
                 growth_samples: int = DEFAULT_GROWTH_SAMPLES):
        self.path = Path(path)
        self.spec = {k: v if isinstance(v, ArraySpec) else ArraySpec.from_json(v) for k, v in spec.items()}
        if not self.spec:
            raise ValueError("spec: at least one array is needed")
        self._growth = int(growth_samples)
        metadata = json_clean(metadata, "metadata")
        self._lock = self._acquire_lock()
        try:
            for partial in self.path.rglob("*.partial"):  # temporary files of writes cut by a kill
                partial.unlink()
            if (self.path / "zarr.json").exists():
                if not resume:
                    raise FileExistsError(f"{self.path}: a dataset exists; pass resume=True to continue "
                                          "it or choose a new path")
                self._open_existing(metadata, kind)
            else:
                self._create(metadata, kind)
            self._data = self._ensure_group(layout.DATA_GROUP, {
                k: (s.shape, s.dtype) for k, s in self.spec.items()}, self._attrs[layout.COMMITTED])
            self._rejected = self._ensure_group(layout.REJECTED_GROUP, {
                k: ((), str) for k in layout.REJECTED_KEYS}, self._attrs[layout.REJECTED_COMMITTED])
        except BaseException:
            self._release()
            raise

    def _acquire_lock(self):
        """An exclusive advisory lock on the store's folder (released by the OS if the process dies)."""
        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RuntimeError(f"{self.path}: another writer holds this dataset") from None
        return fd

    def _release(self):
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def _create(self, metadata: dict, kind: str):
        self._attrs = {
            "format": layout.FORMAT, "format_version": layout.FORMAT_VERSION, "kind": kind,
            "dataset_id": uuid.uuid4().hex, "created_utc": _utc_now(), "metadata": metadata,
            "software": software_versions(), "arrays": {k: s.to_json() for k, s in self.spec.items()},
            "resumes": [], layout.COMMITTED: 0, layout.REJECTED_COMMITTED: 0,
        }
        self._root = zarr.create_group(self.path, attributes=self._attrs, overwrite=False)

    def _open_existing(self, metadata: dict, kind: str):
        self._root = zarr.open_group(self.path, mode="r+")
        self._attrs = dict(self._root.attrs)
        if self._attrs.get("format") != layout.FORMAT:
            raise ValueError(f"{self.path}: not a {layout.FORMAT} store")
        if self._attrs.get("format_version") != layout.FORMAT_VERSION:
            raise ValueError(f"{self.path}: layout version {self._attrs.get('format_version')}, this "
                             f"writer writes {layout.FORMAT_VERSION}")
        stored = {"kind": self._attrs["kind"], "arrays": self._attrs["arrays"], "metadata": self._attrs["metadata"]}
        given = {"kind": kind, "arrays": {k: s.to_json() for k, s in self.spec.items()}, "metadata": metadata}
        differ = [k for k in stored if stored[k] != given[k]]
        if differ:
            raise ValueError(f"{self.path}: cannot resume, {', '.join(differ)} differ from the stored dataset")
        self._attrs["resumes"] = self._attrs["resumes"] + [{
            "utc": _utc_now(), layout.COMMITTED: self._attrs[layout.COMMITTED],
            layout.REJECTED_COMMITTED: self._attrs[layout.REJECTED_COMMITTED], "software": software_versions()}]
        self._root.attrs.update({"resumes": self._attrs["resumes"]})

    def _ensure_group(self, name: str, arrays: dict, committed: int) -> zarr.Group:
        """The group ``name`` with its arrays, creating what a kill during creation left missing."""
        group = self._root.require_group(name)
        existing = set(group.array_keys())
        for key, (shape, dtype) in arrays.items():
            if key in existing:
                continue
            if committed:
                raise ValueError(f"{self.path}: array {name}/{key} is missing but {committed} entries "
                                 "are committed; the store was damaged outside the writer")
            group.create_array(key, shape=(0, *shape), chunks=(1, *shape), dtype=dtype,
                               fill_value="" if dtype is str else 0)
        return group

    def __len__(self) -> int:
        return self._attrs[layout.COMMITTED]

    @property
    def n_rejected(self) -> int:
        """Entries in the rejected-samples log."""
        return self._attrs[layout.REJECTED_COMMITTED]

    @property
    def dataset_id(self) -> str:
        return self._attrs["dataset_id"]

    def _validated(self, sample: dict) -> dict:
        missing = sorted(set(self.spec) - set(sample))
        extra = sorted(set(sample) - set(self.spec))
        if missing or extra:
            raise ValueError(f"sample: missing keys {missing}, unexpected keys {extra}")
        out = {}
        for key, spec in self.spec.items():
            value = np.asarray(sample[key])
            if value.shape != spec.shape:
                raise ValueError(f"sample[{key!r}]: expected shape {spec.shape}, got {value.shape}")
            want = np.dtype(spec.dtype)
            if want.kind == "f":
                if value.dtype.kind not in "fiub":
                    raise ValueError(f"sample[{key!r}]: expected numbers ({want}), got {value.dtype}")
                if not np.all(np.isfinite(value)):
                    raise ValueError(f"sample[{key!r}]: contains NaN or inf")
            elif value.dtype != want and not (value.ndim == 0 and want.kind in "iu"
                                              and value.dtype.kind in "iu" and value == int(value)):
                raise ValueError(f"sample[{key!r}]: expected dtype {want}, got {value.dtype}")
            out[key] = value.astype(want)
        return out

    def _write_entry(self, group: zarr.Group, values: dict, index: int):
        """Write one entry's chunks at ``index``, growing the arrays first when they are full."""
        for key, value in values.items():
            arr = group[key]
            if arr.shape[0] <= index:
                arr.resize((index + self._growth, *arr.shape[1:]))
            arr[index] = value

    def _commit(self, attr: str, count: int):
        self._root.attrs.update({attr: count})
        self._attrs[attr] = count

    def append(self, sample: dict) -> int:
        """Store one sample; return its index. The sample is durable when this returns."""
        values = self._validated(sample)
        index = len(self)
        self._write_entry(self._data, values, index)
        self._commit(layout.COMMITTED, index + 1)
        return index

    def reject(self, reason: str, record: dict | None = None) -> int:
        """Log a rejected sample (e.g. a failed grasp) with its reason and a JSON record; return its index."""
        if not reason:
            raise ValueError("reject: a non-empty reason is needed")
        record = json_clean(record or {}, "reject record")
        index = self.n_rejected
        self._write_entry(self._rejected, {"reason": reason, "record": json.dumps(record)}, index)
        self._commit(layout.REJECTED_COMMITTED, index + 1)
        return index

    def close(self):
        """Trim every array to its committed length and release the lock."""
        if self._lock is None:
            return
        for group, n in ((self._data, len(self)), (self._rejected, self.n_rejected)):
            for _, arr in group.arrays():
                if arr.shape[0] != n:
                    arr.resize((n, *arr.shape[1:]))
        self._release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
