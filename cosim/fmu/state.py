"""A safe, versioned byte format for FMU states: a typed header, then raw arrays, no pickle.

Layout: the magic ``b"AVISFMUS"``, the format version and the header length as
little-endian ``uint32``, the header (UTF-8 JSON: model identifier, GUID and the
state tree, where every numpy array is a reference ``{"__array__": [dtype, shape,
offset, nbytes]}`` into the payload), then the payload. Decoding reads JSON and
raw bytes only, so crafted bytes cannot run code; :func:`check_like` then holds a
decoded state against a template of the receiving instance's own state.
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np

__all__ = ["MAGIC", "VERSION", "StateFormatError", "encode_state", "decode_state",
           "check_like"]

MAGIC = b"AVISFMUS"
VERSION = 1
_DTYPES = ("<f8", "<i8", "|u1", "|b1")      # the only array types a state holds
_HEAD = struct.Struct("<II")
_MAX_DIMS = 8
_MAX_DEPTH = 32


class StateFormatError(ValueError):
    """Bytes that are not an FMU state of this format, or a state that does not fit."""


def _pack(node, payload: bytearray):
    if isinstance(node, np.ndarray):
        a = np.ascontiguousarray(node)
        dt = a.dtype.str
        if dt not in _DTYPES:
            a = a.astype("<f8")
            dt = "<f8"
        ref = {"__array__": [dt, list(a.shape), len(payload), a.nbytes]}
        payload += a.tobytes()
        return ref
    if isinstance(node, dict):
        if not all(isinstance(k, str) for k in node):
            raise StateFormatError("state keys must be strings")
        return {k: _pack(v, payload) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [_pack(v, payload) for v in node]
    if isinstance(node, (np.bool_, np.integer, np.floating)):
        return node.item()
    if node is None or isinstance(node, (bool, int, float, str)):
        return node
    raise StateFormatError(f"cannot store a {type(node).__name__} in an FMU state")


def encode_state(model: str, guid: str, tree) -> bytes:
    """Bytes of ``tree`` (dicts, lists, numbers, strings and numpy arrays).

    Parameters
    ----------
    model : str
        Model identifier.
    guid : str
        The FMU's GUID.
    tree : object
        The state: dicts, lists, numbers, strings and numpy arrays.
    """
    payload = bytearray()
    header = json.dumps({"model": model, "guid": guid, "state": _pack(tree, payload)},
                        allow_nan=True, separators=(",", ":")).encode("utf-8")
    return MAGIC + _HEAD.pack(VERSION, len(header)) + header + bytes(payload)


def _unpack(node, payload: memoryview, depth: int = 0):
    if depth > _MAX_DEPTH:
        raise StateFormatError("the state header nests too deep")
    if isinstance(node, str):
        try:
            node.encode("utf-8")          # JSON admits lone surrogates; C hosts cannot
        except UnicodeEncodeError:
            raise StateFormatError("a string of the state is not valid Unicode") from None
        return node
    if isinstance(node, dict):
        if set(node) == {"__array__"}:
            ref = node["__array__"]
            def count_ok(n):
                return isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= len(payload)
            if not (isinstance(ref, list) and len(ref) == 4 and ref[0] in _DTYPES
                    and isinstance(ref[1], list) and len(ref[1]) <= _MAX_DIMS
                    and all(count_ok(n) for n in ref[1]) and all(count_ok(n) for n in ref[2:])):
                raise StateFormatError("malformed array reference in the state header")
            dt, shape, off, nbytes = ref
            count = math.prod(shape)
            if count * np.dtype(dt).itemsize != nbytes or off + nbytes > len(payload):
                raise StateFormatError("an array of the state lies outside its bytes")
            a = np.frombuffer(payload[off:off + nbytes], dtype=dt).reshape(shape).copy()
            if dt == "|b1" and np.any(a.view(np.uint8) > 1):
                raise StateFormatError("a Boolean array of the state holds other bytes")
            return a
        return {_unpack(k, payload, depth + 1): _unpack(v, payload, depth + 1)
                for k, v in node.items()}
    if isinstance(node, list):
        return [_unpack(v, payload, depth + 1) for v in node]
    return node


def decode_state(data: bytes) -> tuple[str, str, object]:
    """``(model, guid, tree)`` from bytes of :func:`encode_state`; raises StateFormatError.

    Parameters
    ----------
    data : bytes
        Serialised state.
    """
    data = bytes(data)
    n0 = len(MAGIC) + _HEAD.size
    if len(data) < n0 or not data.startswith(MAGIC):
        raise StateFormatError(f"not an FMU state of this project ({len(data)} bytes without "
                               "the AVISFMUS header)")
    version, n = _HEAD.unpack_from(data, len(MAGIC))
    if version != VERSION:
        raise StateFormatError(f"FMU state format version {version}; this FMU reads "
                               f"version {VERSION}")
    if n0 + n > len(data):
        raise StateFormatError(f"truncated FMU state: the header needs {n} bytes, "
                               f"{len(data) - n0} follow")
    try:
        head = json.loads(data[n0:n0 + n].decode("utf-8"))
    except (ValueError, RecursionError, MemoryError) as exc:   # JSON, UTF-8, huge ints
        raise StateFormatError(f"corrupt FMU state header ({type(exc).__name__})") from None
    if not (isinstance(head, dict) and isinstance(head.get("model"), str)
            and isinstance(head.get("guid"), str) and "state" in head):
        raise StateFormatError("corrupt FMU state header (no model, GUID and state)")
    try:
        tree = _unpack(head["state"], memoryview(data)[n0 + n:])
    except StateFormatError:
        raise
    except (TypeError, ValueError, OverflowError, RecursionError, MemoryError) as exc:
        raise StateFormatError(f"corrupt FMU state ({type(exc).__name__})") from None
    return head["model"], head["guid"], tree


def check_like(state, template, path: str = "state") -> None:
    """Raise StateFormatError unless ``state`` has the structure, types and array shapes
    of ``template`` (the receiving instance's own state).

    Parameters
    ----------
    state : object
        A decoded state tree.
    template : object
        The instance's own state tree, which ``state`` must match in structure, types
        and shapes.
    path : str
        Where in the tree, for messages.
    """
    if isinstance(template, np.ndarray):
        if not (isinstance(state, np.ndarray) and state.shape == template.shape
                and state.dtype == template.dtype):
            got = (f"{state.dtype} {state.shape}" if isinstance(state, np.ndarray)
                   else type(state).__name__)
            raise StateFormatError(f"{path}: expected a {template.dtype} array of shape "
                                   f"{template.shape}, got {got}")
        return
    if isinstance(template, dict):
        if not isinstance(state, dict) or set(state) != set(template):
            keys = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise StateFormatError(f"{path}: expected the keys {sorted(template)}, got {keys}")
        for k in template:
            check_like(state[k], template[k], f"{path}.{k}")
        return
    if isinstance(template, (list, tuple)):
        if not isinstance(state, (list, tuple)) or len(state) != len(template):
            raise StateFormatError(f"{path}: expected {len(template)} items")
        for i, (s, t) in enumerate(zip(state, template, strict=True)):
            check_like(s, t, f"{path}[{i}]")
        return
    if template is None or state is None:
        return                                   # an optional value (an error message)
    want, got = _kind(template), _kind(state)
    if want != got and not (want == "float" and got == "int"):
        raise StateFormatError(f"{path}: expected a {want}, got {got}")


def _kind(x) -> str:
    if isinstance(x, (bool, np.bool_)):
        return "bool"
    if isinstance(x, (int, np.integer)):
        return "int"
    if isinstance(x, (float, np.floating)):
        return "float"
    return "str" if isinstance(x, str) else type(x).__name__
