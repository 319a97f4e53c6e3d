"""The wire format between the grader and a sandbox: frames, and values as data.

A frame is (magic, header length, payload length) + a JSON header + a binary
payload. Values cross as a JSON tree plus numeric arrays packed as ``.npy``
blobs (loaded with ``allow_pickle=False``): data, never objects.
"""
from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

# The classes values are encoded from and decoded into. The sandbox binds its
# edition's before any student code runs (a submission that replaces
# irl_lab.MDP cannot change how its inputs are built); the grader binds the
# reference's on first use. This module imports nothing of irl_lab, so the
# zygote can load it without holding the reference.
_CLASSES: dict = {}


def bind_classes(**classes) -> None:
    _CLASSES.update(classes)


def _cls(name: str):
    c = _CLASSES.get(name)
    if c is None:
        import irl_lab

        c = getattr(irl_lab, name, None)
        if c is None:
            raise ValueError(f"irl_lab.{name} is not available here")
        _CLASSES[name] = c
    return c


GiB = 1024 ** 3


MiB = 1024 ** 2


@dataclass(frozen=True)
class Cell:
    """One code cell of a submission: its index among code cells (from 1) and source."""

    index: int
    source: str


@dataclass(frozen=True)
class RngSeed:
    """Stands for ``np.random.default_rng(seed)`` in a graded call's arguments.

    A Generator cannot cross the boundary as data; its seed can, and each side
    builds a fresh generator from it.
    """

    seed: int


MAGIC = b"IRL1"


FRAME = struct.Struct(">4sIQ")  # magic, header length, payload length


MAX_HEADER = 4 * MiB


def encode_frame(header: dict, payload: bytes = b"") -> bytes:
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    return FRAME.pack(MAGIC, len(head), len(payload)) + head + payload


NUMERIC_KINDS = "biuf"


def encode_value(value: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """Encode arguments as a JSON tree plus a dict of numeric arrays.

    Supported: numbers, strings, None, numeric ndarrays, :class:`irl_lab.MDP`,
    :class:`irl_lab.Trajectories`, :class:`irl_lab.Demonstration`,
    :class:`RngSeed`, and tuples, lists and str-keyed dicts of those.
    """
    arrays: dict[str, np.ndarray] = {}
    _MDP, _Trajectories = _cls("MDP"), _cls("Trajectories")
    try:
        _Demonstration = _cls("Demonstration")
    except ValueError:
        _Demonstration = ()

    def arr(a) -> dict:
        a = np.asarray(a)
        if a.dtype.kind not in NUMERIC_KINDS:
            raise TypeError(f"cannot send an array of dtype {a.dtype}")
        key = f"a{len(arrays)}"
        arrays[key] = a
        return {"$a": key}

    def enc(v):
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, (int, np.integer)):
            return {"$int": int(v)}
        if isinstance(v, (float, np.floating)):
            return {"$float": float(v)}
        if isinstance(v, np.ndarray):
            return arr(v)
        if isinstance(v, _MDP):
            P = v.P
            return {
                "$mdp": {
                    "data": arr(P.data),
                    "indices": arr(P.indices),
                    "indptr": arr(P.indptr),
                    "shape": [int(P.shape[0]), int(P.shape[1])],
                    "n_actions": v.n_actions,
                    "features": arr(v.features),
                    "gamma": float(v.gamma),
                    "initial": arr(v.initial),
                }
            }
        if isinstance(v, _Trajectories):
            return {"$traj": {"states": arr(v.states), "actions": arr(v.actions)}}
        if isinstance(v, _Demonstration):
            return {"$demo": {"mdp": enc(v.mdp), "eta": arr(v.eta), "loss": arr(v.loss),
                              "weight": float(v.weight)}}
        if isinstance(v, RngSeed):
            return {"$rng": int(v.seed)}
        if isinstance(v, _Fields):
            return {"$fields": {"class": v.cls, "fields": {str(k): enc(x) for k, x in v.fields.items()}}}
        if isinstance(v, tuple):
            return {"$tuple": [enc(x) for x in v]}
        if isinstance(v, list):
            return [enc(x) for x in v]
        if isinstance(v, dict):
            if not all(isinstance(k, str) for k in v):
                raise TypeError("only str-keyed dicts can be sent")
            return {"$dict": {k: enc(x) for k, x in v.items()}}
        raise TypeError(f"cannot send a {type(v).__name__} to the sandbox")

    return enc(value), arrays


def decode_value(tree: Any, arrays: dict[str, np.ndarray]) -> Any:
    """Inverse of :func:`encode_value` (arrays come back writable copies)."""

    def dec(v):
        if isinstance(v, list):
            return [dec(x) for x in v]
        if not isinstance(v, dict):
            return v
        if "$a" in v:
            return np.array(arrays[v["$a"]])
        if "$int" in v:
            return int(v["$int"])
        if "$float" in v:
            return float(v["$float"])
        if "$tuple" in v:
            return tuple(dec(x) for x in v["$tuple"])
        if "$dict" in v:
            return {k: dec(x) for k, x in v["$dict"].items()}
        if "$rng" in v:
            return np.random.default_rng(int(v["$rng"]))
        if "$fields" in v:
            f = v["$fields"]
            return _result_class(str(f["class"]))(**{str(k): dec(x) for k, x in f["fields"].items()})
        if "$traj" in v:
            t = v["$traj"]
            return _cls("Trajectories")(dec(t["states"]), dec(t["actions"]))
        if "$demo" in v:
            d = v["$demo"]
            return _cls("Demonstration")(dec(d["mdp"]), dec(d["eta"]), dec(d["loss"]), float(d["weight"]))
        if "$mdp" in v:
            m = v["$mdp"]
            P = sp.csr_matrix((dec(m["data"]), dec(m["indices"]), dec(m["indptr"])), shape=tuple(m["shape"]))
            return _cls("MDP")(P, dec(m["features"]), m["gamma"], dec(m["initial"]), n_actions=m["n_actions"])
        raise ValueError(f"unknown encoded value {sorted(v)}")

    return dec(tree)


def _result_class(name: str) -> type:
    """A plain record class named like the grader's result class (``BCResult``): fields, no code."""
    import types

    cls = _RESULT_CLASSES.get(name)
    if cls is None:
        cls = _RESULT_CLASSES[name] = type(name if name.isidentifier() else "Result", (types.SimpleNamespace,),
                                           {"__module__": "irl_lab"})
    return cls


_RESULT_CLASSES: dict = {}


def encode_result(value: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """A reference's return value as data for the sandbox (the upstream call-back's reply).

    Numbers, numeric arrays, and tuples and lists of them, as :func:`encode_value`; a result
    object (a dataclass such as ``BCResult``) as its fields that are numbers, strings or
    numeric arrays (the others, an evaluator or a history, stay in the grader), rebuilt in the
    sandbox as a plain record of the same class name.
    """
    import dataclasses

    def plain(v):
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            fields = {}
            for f in dataclasses.fields(v):
                x = getattr(v, f.name)
                if x is None or isinstance(x, (bool, int, float, str, np.integer, np.floating)) or (
                        isinstance(x, np.ndarray) and x.dtype.kind in NUMERIC_KINDS):
                    fields[f.name] = x
            return _Fields(type(v).__name__, fields)
        if isinstance(v, tuple):
            return tuple(plain(x) for x in v)
        if isinstance(v, list):
            return [plain(x) for x in v]
        return v

    tree, arrays = encode_value(plain(value))
    return tree, arrays


@dataclass(frozen=True)
class _Fields:
    """A result object's data fields on their way to the sandbox."""

    cls: str
    fields: dict


def pack_arrays(arrays: dict[str, np.ndarray]) -> bytes:
    """Arrays as one payload: a JSON index (key, byte length) then ``.npy`` blobs.

    ``.npy`` rather than ``.npz`` keeps ``zipfile`` (and its codecs) out of the
    sandbox's import path.
    """
    blobs, index = [], []
    for key, a in arrays.items():
        buf = io.BytesIO()
        np.save(buf, np.asarray(a), allow_pickle=False)  # keeps 0-d arrays 0-d
        blobs.append(buf.getvalue())
        index.append([key, len(blobs[-1])])
    head = json.dumps(index).encode()
    return struct.pack(">I", len(head)) + head + b"".join(blobs)


def unpack_arrays(payload: bytes) -> dict[str, np.ndarray]:
    if not payload:
        return {}
    (n,) = struct.unpack_from(">I", payload)
    index = json.loads(payload[4:4 + n])
    out, pos = {}, 4 + n
    for key, length in index:
        blob = payload[pos:pos + int(length)]
        pos += int(length)
        # allow_pickle=False: an object array from the child is refused, never unpickled.
        out[str(key)] = np.load(io.BytesIO(blob), allow_pickle=False)
    if pos != len(payload):
        raise ValueError("trailing bytes in an array payload")
    return out


def decode_output(tree: Any, arrays: dict) -> Any:
    if isinstance(tree, dict) and "$a" in tree:
        return arrays[tree["$a"]]
    if isinstance(tree, list):
        return tuple(decode_output(t, arrays) for t in tree)
    if isinstance(tree, dict) and "$attrs" in tree:
        return {str(k): decode_output(v, arrays) for k, v in tree["$attrs"].items()}
    raise ValueError("malformed output")


class BadOutput(Exception):
    pass


def bad_output_message(exc: BaseException) -> str:
    if isinstance(exc, BadOutput):
        return str(exc)
    try:
        return f"your return value could not be turned into a numeric array ({type(exc).__name__}: {exc})"[:400]
    except BaseException:
        return "your return value could not be turned into a numeric array"


def encode_output(ret: Any, spec: Any, max_bytes: int) -> tuple[Any, dict]:  # pragma: no cover - child
    out: dict = {}

    def one(v: Any, what: str):
        if v is None:
            raise BadOutput(f"{what} is None (a missing `return`?)")
        a = np.asarray(v)
        if a.dtype.kind not in NUMERIC_KINDS:
            kind = "complex numbers" if a.dtype.kind == "c" else f"dtype {a.dtype} (not numbers)"
            raise BadOutput(f"{what} holds {kind}; return real numbers")
        if a.nbytes > max_bytes:
            raise BadOutput(f"{what} is an array of {a.size} elements, far too large")
        key = f"o{len(out)}"
        out[key] = np.array(a, copy=True)
        return {"$a": key}

    if spec == "array":
        return one(ret, "your return value"), out
    if isinstance(spec, dict) and "tuple" in spec:
        n = int(spec["tuple"])
        if not isinstance(ret, (tuple, list)) or len(ret) != n:
            raise BadOutput(f"your function must return a tuple of {n} values, got {type(ret).__name__}")
        return [one(v, f"item {i} of your return value") for i, v in enumerate(ret)], out
    if isinstance(spec, dict) and "attrs" in spec:
        tree = {}
        for name in spec["attrs"]:
            if not hasattr(ret, name):
                raise BadOutput(f"your return value has no attribute {name!r}")
            tree[name] = one(getattr(ret, name), f"attribute {name!r} of your return value")
        return {"$attrs": tree}, out
    raise BadOutput(f"unknown output spec {spec!r}")
