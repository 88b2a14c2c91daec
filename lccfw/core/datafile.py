"""Data-only files: JSON documents (and ``.npz`` arrays beside them), never pickle.

Anything lccfw reads back from disk (a checkpoint, a run directory someone sent you) is read as
data: ``json.loads`` and ``numpy.load(..., allow_pickle=False)``, then turned into lccfw's own
records by name from a fixed list. Nothing in a file can name a class or a function to call, so
loading a hostile file can fail, but never run code.

A document is one JSON object::

    {"lccfw": "<kind>", "format": 2, "sha256": "<hex>", "content": <tree>}

``sha256`` is the hash of the canonical JSON of ``content`` (followed by the SHA-256 of the
``.npz`` file, for a document with arrays beside it): a truncated, zeroed or edited file is
reported as damaged instead of being half-read. The hash detects accidents, it is not a
signature: a hostile file can carry a matching hash, and is still only data.

Inside ``content`` plain JSON values stand for themselves; a few markers carry what JSON lacks:

- ``{"$float": "inf"}`` (``"-inf"``, ``"nan"``): a non-finite float;
- ``{"$array": {"dtype": "<f8", "shape": [3], "base64": "..."}}``: a numpy array inline, its
  bytes exactly (dtypes: bool, integers, floats, unicode strings);
- ``{"$npz": "a0"}``: array ``a0`` of the ``.npz`` file beside the document;
- ``{"$record": "EpisodeResult", "fields": {...}}``: one of the records of :data:`RECORDS`.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import io
import json
import math
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np

from lccfw.core.records import ConditionOutcome, EpisodeResult, EpisodeSpec, Evaluation, Hold, StageResult, Trajectory

__all__ = ["DataError", "FORMAT", "to_data", "from_data", "encode_document", "decode_document", "read_npz", "RECORDS"]

FORMAT = 2

#: dtype kinds an array in a file may have (no objects, no void/structured types)
_KINDS = frozenset("biufU")


class DataError(ValueError):
    """A file's content is not what lccfw writes (the caller adds which file)."""


def _records() -> dict[str, type]:
    return {
        cls.__name__: cls
        for cls in (EpisodeResult, Hold, Trajectory, EpisodeSpec, Evaluation, StageResult, ConditionOutcome)
    }


#: the only classes a document can build (by name), each a frozen dataclass of data fields
RECORDS: Callable[[], dict[str, type]] = _records


def _check_array(a: np.ndarray) -> np.ndarray:
    if a.dtype.kind not in _KINDS or a.dtype.hasobject:
        raise DataError(f"arrays of dtype {a.dtype} are not data lccfw stores")
    return a


def to_data(obj: Any, arrays: dict[str, np.ndarray] | None = None) -> Any:
    """``obj`` as a JSON tree (see the module docstring). With ``arrays``, numpy arrays are moved
    into it (for an ``.npz``) instead of inlined."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else {"$float": repr(f)}
    if isinstance(obj, np.ndarray):
        a = _check_array(np.ascontiguousarray(obj))
        if arrays is not None:
            key = f"a{len(arrays)}"
            arrays[key] = a
            return {"$npz": key}
        return {
            "$array": {"dtype": a.dtype.str, "shape": list(a.shape), "base64": base64.b64encode(a.tobytes()).decode()}
        }
    if isinstance(obj, list | tuple):
        return [to_data(v, arrays) for v in obj]
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str) or k.startswith("$"):
                raise DataError(f"a key of stored data must be a string not starting with '$', got {k!r}")
            out[k] = to_data(v, arrays)
        return out
    if dataclasses.is_dataclass(obj) and type(obj).__name__ in RECORDS():
        fields = {f.name: to_data(getattr(obj, f.name), arrays) for f in dataclasses.fields(obj)}
        return {"$record": type(obj).__name__, "fields": fields}
    raise DataError(
        f"{type(obj).__name__} is not data lccfw can store (plain numbers, strings, lists, dicts and numpy arrays)"
    )


def from_data(tree: Any, arrays: Any = None) -> Any:
    """The inverse of :func:`to_data`; anything else than what it writes is a :class:`DataError`."""
    if tree is None or isinstance(tree, bool | int | float | str):
        return tree
    if isinstance(tree, list):
        return [from_data(v, arrays) for v in tree]
    if not isinstance(tree, dict):
        raise DataError(f"unexpected {type(tree).__name__} in stored data")
    if len(tree) == 1 and "$float" in tree:
        text = tree["$float"]
        if text not in ("inf", "-inf", "nan"):
            raise DataError(f"bad non-finite float {text!r}")
        return float(text)
    if len(tree) == 1 and "$array" in tree:
        spec = tree["$array"]
        if not isinstance(spec, dict) or set(spec) != {"dtype", "shape", "base64"}:
            raise DataError("bad inline array")
        dtype = np.dtype(str(spec["dtype"]))
        shape = spec["shape"]
        if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
            raise DataError(f"bad array shape {shape!r}")
        if dtype.kind not in _KINDS:
            raise DataError(f"arrays of dtype {dtype} are not data lccfw stores")
        raw = base64.b64decode(str(spec["base64"]), validate=True)
        if len(raw) != dtype.itemsize * math.prod(shape):
            raise DataError(f"an inline array of shape {shape} and dtype {dtype} has {len(raw)} bytes")
        return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()
    if len(tree) == 1 and "$npz" in tree:
        key = tree["$npz"]
        if arrays is None or not isinstance(key, str) or key not in arrays:
            raise DataError(f"the array {key!r} is not in the .npz file")
        return _check_array(np.asarray(arrays[key]))
    if set(tree) == {"$record", "fields"}:
        cls = RECORDS().get(tree["$record"]) if isinstance(tree["$record"], str) else None
        if cls is None or not isinstance(tree["fields"], dict):
            raise DataError(f"{tree['$record']!r} is not a record lccfw stores")
        names = {f.name: f for f in dataclasses.fields(cls)}
        values = {}
        for k, v in tree["fields"].items():
            if k not in names:
                raise DataError(f"record {cls.__name__} has no field {k!r}")
            value = from_data(v, arrays)
            if isinstance(value, list) and str(names[k].type).startswith("tuple"):
                value = tuple(value)
            values[k] = value
        try:
            return cls(**values)
        except TypeError as exc:
            raise DataError(f"record {cls.__name__}: {exc}") from None
    if any(k.startswith("$") for k in tree):
        raise DataError(f"unknown marker in stored data: {sorted(tree)}")
    return {k: from_data(v, arrays) for k, v in tree.items()}


def _canonical(tree: Any) -> bytes:
    return json.dumps(tree, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _digest(tree: Any, npz: bytes | None) -> str:
    h = hashlib.sha256(_canonical(tree))
    if npz is not None:
        h.update(hashlib.sha256(npz).hexdigest().encode())
    return h.hexdigest()


def encode_document(kind: str, obj: Any, *, with_npz: bool = False) -> tuple[bytes, bytes | None]:
    """The JSON bytes of a document holding ``obj``, and (``with_npz``) the ``.npz`` bytes of its
    arrays, to be written beside it."""
    arrays: dict[str, np.ndarray] | None = {} if with_npz else None
    tree = to_data(obj, arrays)
    npz = None
    if arrays is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        npz = buf.getvalue()
    doc = {"lccfw": kind, "format": FORMAT, "sha256": _digest(tree, npz), "content": tree}
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode() + b"\n", npz


def read_npz(data: bytes) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file's bytes, read without pickle (object arrays are refused)."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {k: _check_array(npz[k]) for k in npz.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise DataError(f"not a data-only .npz file ({type(exc).__name__}: {exc})") from None


def decode_document(data: bytes, kind: str, *, npz: bytes | None = None) -> Any:
    """The object in a document's bytes, after checking its kind, format and hash."""
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DataError(f"not a JSON document ({type(exc).__name__}: {str(exc)[:80]})") from None
    if not isinstance(doc, dict) or doc.get("lccfw") != kind:
        found = doc.get("lccfw") if isinstance(doc, dict) else type(doc).__name__
        raise DataError(f"not an lccfw {kind} document (it says {found!r})")
    if doc.get("format") != FORMAT:
        raise DataError(f"format {doc.get('format')!r}; this lccfw reads format {FORMAT}")
    tree = doc.get("content")
    try:
        digest = _digest(tree, npz)
    except (TypeError, ValueError, RecursionError):
        digest = None
    if digest is None or doc.get("sha256") != digest:
        raise DataError("its content hash does not match (the file was damaged or edited)")
    arrays = read_npz(npz) if npz is not None else None
    try:
        return from_data(tree, arrays)
    except DataError:
        raise
    except (TypeError, ValueError, KeyError, RecursionError, base64.binascii.Error) as exc:
        raise DataError(f"{type(exc).__name__}: {exc}") from None
