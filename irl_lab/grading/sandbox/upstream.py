"""The grader's side of the upstream call-back: references computed here, never in a sandbox.

A downstream graded function (``feature_expectations``) is graded with irl_lab's version of
the functions it builds on (``occupancy_measure``), so one mistake costs once. The sandbox's
edition holds a stub of that name that sends its arguments over the wire
(:mod:`.child`); :class:`Upstream` answers it in the grader's process. The sandbox never holds
the reference's code, so no channel between two sandboxes can carry it.

The call-back must not become an oracle for the upstream function's own hidden cases, so it
answers only

* while the grader is calling a downstream function on one of its cases (never during the
  notebook's top level, nor while another function is called);
* for the names this downstream function uses;
* for an MDP the case handed to the sandbox (every MDP in the arguments must equal one of the
  case's: an upstream function's hidden cases have MDPs of their own);
* at most :data:`MAX_CALLS_PER_CASE` times per case (arguments and replies are bounded by the
  frame size, ``Limits.message_bytes``), with the reference's own solver settings (the keywords
  in :data:`SOLVER_KEYWORDS` are dropped: the grader's time is not the student's to spend).

Answers and refusals are counted per upstream name in :attr:`Upstream.log` (results.json's
``extra_data.upstream_calls``). Replies are data: numbers, numeric arrays, and a result object's
numeric fields (:func:`.wire.encode_result`).
"""
from __future__ import annotations

import hashlib
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np

from .wire import NUMERIC_KINDS, pack_arrays, unpack_arrays, decode_value, encode_result

#: Call-backs answered per graded call (a correct downstream function makes one or a few).
MAX_CALLS_PER_CASE = 64
#: Keywords that only steer how a reference converges (or hand it an object): the grader drops
#: them and computes with its defaults, so a call-back cannot ask the grader for a long solve.
SOLVER_KEYWORDS = frozenset({"tol", "max_iter", "n_iter", "initial_values", "initial_policy", "method",
                             "evaluator", "warm_start"})


def _mdps(value: Any, out: list) -> list:
    """Every MDP in ``value`` (also a Demonstration's), in order."""
    import irl_lab

    if isinstance(value, irl_lab.MDP):
        out.append(value)
    elif isinstance(value, irl_lab.Demonstration):
        out.append(value.mdp)
    elif isinstance(value, (list, tuple)):
        for v in value:
            _mdps(v, out)
    elif isinstance(value, dict):
        for v in value.values():
            _mdps(v, out)
    return out


def mdp_key(mdp) -> str:
    """A digest of what an MDP is (transitions, features, discount, start), whatever its CSR layout."""
    P = mdp.P.tocsr(copy=True)
    P.sum_duplicates()
    P.eliminate_zeros()
    P.sort_indices()
    h = hashlib.sha256()
    for a in (P.data.astype(np.float64), P.indices.astype(np.int64), P.indptr.astype(np.int64),
              np.asarray(mdp.features, dtype=np.float64), np.asarray(mdp.initial, dtype=np.float64)):
        h.update(repr(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((P.shape, int(mdp.n_actions), float(mdp.gamma))).encode())
    return h.hexdigest()


class Upstream:
    """Answers one session's upstream call-backs.

    Parameters
    ----------
    references : mapping of str to callable
        Upstream name (``"occupancy_measure"``) -> irl_lab's function, called in this process.
    downstream : sequence of str
        The functions whose graded calls may use them.
    """

    def __init__(self, references: Mapping[str, Callable], downstream: Sequence[str]):
        self.references = dict(references)
        self.downstream = list(downstream)
        self.log: dict = {name: {"answered": 0, "refused": 0} for name in self.references}
        self.refusals: list = []  # the first few reasons, for tests and the instructor
        self._function: Optional[str] = None
        self._call_id: Optional[int] = None
        self._mdps: set = set()
        self._count = 0

    def begin(self, function: str, call_id: int, args: tuple, kwargs: dict) -> None:
        """A graded call of ``function`` starts, on these arguments."""
        self._function, self._call_id, self._count = function, call_id, 0
        self._mdps = {mdp_key(m) for m in _mdps((args, kwargs), [])}

    def end(self) -> None:
        self._function = self._call_id = None
        self._mdps = set()

    def _refuse(self, name: str, why: str) -> tuple[dict, bytes]:
        if name in self.log:
            self.log[name]["refused"] += 1
        if len(self.refusals) < 20:
            self.refusals.append(why)
        return {"kind": "upstream_result", "error": {"type": "RuntimeError", "message": why[:400]}}, b""

    def answer(self, header: dict, payload: bytes) -> tuple[dict, bytes]:
        """The reply frame (header, payload) to one ``{"kind": "upstream"}`` frame."""
        name = str(header.get("function", ""))[:100]
        reply, data = self._answer(name, header, payload)
        reply["id"] = header.get("id") if isinstance(header.get("id"), int) else None
        return reply, data

    def _answer(self, name: str, header: dict, payload: bytes) -> tuple[dict, bytes]:
        who = " or ".join(self.downstream) or "a downstream graded function"
        if name not in self.references:
            return self._refuse(name, f"irl_lab.{name} is not computed by the grader while "
                                      f"{who} is graded")
        if self._function is None:
            return self._refuse(name, f"irl_lab.{name} is computed by the grader only while {who} runs "
                                      "on a hidden case, not at the top level of the notebook")
        if self._function not in self.downstream:
            return self._refuse(name, f"irl_lab.{name} is computed by the grader only while {who} runs, "
                                      f"not while {self._function} does")
        if header.get("id") != self._call_id:
            return self._refuse(name, f"irl_lab.{name} was asked for outside the running graded call")
        self._count += 1
        if self._count > MAX_CALLS_PER_CASE:
            return self._refuse(name, f"irl_lab.{name} is computed by the grader at most "
                                      f"{MAX_CALLS_PER_CASE} times per hidden case")
        try:
            arrays = unpack_arrays(payload)
            if any(a.dtype.kind not in NUMERIC_KINDS for a in arrays.values()):
                raise ValueError("non-numeric array")
            call = decode_value(header.get("tree"), arrays)
            args, kwargs = tuple(call["args"]), dict(call["kwargs"])
        except Exception as exc:
            return self._refuse(name, f"the arguments of irl_lab.{name} could not be read "
                                      f"({type(exc).__name__}: {str(exc)[:200]})")
        kwargs = {k: v for k, v in kwargs.items() if k not in SOLVER_KEYWORDS}
        found = _mdps((args, kwargs), [])
        if not found or any(mdp_key(m) not in self._mdps for m in found):
            return self._refuse(name, f"irl_lab.{name} is computed by the grader only for the MDP of the "
                                      f"hidden case {self._function} is running on (pass the MDP it received)")
        try:
            ret = self.references[name](*args, **kwargs)
        except Exception as exc:  # the student's arguments are wrong (or a solver failed): say so, as irl_lab would
            self.log[name]["answered"] += 1
            kind = "ValueError" if isinstance(exc, (ValueError, TypeError)) else "RuntimeError"
            return {"kind": "upstream_result", "error": {"type": kind,
                                                         "message": f"irl_lab.{name}: {str(exc)[:380]}"}}, b""
        tree, out = encode_result(ret)
        self.log[name]["answered"] += 1
        return {"kind": "upstream_result", "value": tree}, pack_arrays(out)
