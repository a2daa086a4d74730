"""FMU state of the slaves: take, check and restore it, and its bytes (cosim.fmu.state)."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from xml.etree.ElementTree import ParseError
from xml.etree.ElementTree import parse as parse_xml

import numpy as np

from .state import StateFormatError, check_like, decode_state, encode_state

__all__ = ["FmuSnapshot", "nonfinite", "short_repr"]


def short_repr(x, limit: int = 40) -> str:
    """``repr(x)``, cut to ``limit`` characters (a crafted 10**400 has 401 digits).

    Parameters
    ----------
    x : object
        Any value.
    limit : int
        Longest text returned, before the ``...`` that marks a cut.
    """
    text = repr(x)
    return text if len(text) <= limit else text[:limit] + "..."


def nonfinite(node, path: str) -> str | None:
    """``"path[i] = inf"`` for the first NaN or infinite float in a state tree, else None.

    Parameters
    ----------
    node : object
        Dicts, lists, numbers, strings and numpy arrays (a decoded state tree).
    path : str
        Where ``node`` is, for the message.
    """
    if isinstance(node, np.ndarray):
        if node.dtype.kind in "fc" and not np.isfinite(node).all():
            at = np.argwhere(~np.isfinite(node))[0]
            return f"{path}[{','.join(str(int(i)) for i in at)}] = {float(node[tuple(at)])!r}"
        return None
    if isinstance(node, float):
        return None if math.isfinite(node) else f"{path} = {node!r}"
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, (list, tuple)):
        items = enumerate(node)
    else:
        return None
    for key, value in items:
        found = nonfinite(value, f"{path}.{key}" if isinstance(key, str) else f"{path}[{key}]")
        if found is not None:
            return found
    return None


class FmuSnapshot:
    """Mixin of :class:`~cosim.fmu.slave.ArraySlave`: fmi2Get/Set/(De)SerializeFMUstate.

    A state holds the Real values, the other variables, the subclass's internal state
    (:meth:`internal_state`), the error and initialisation flags and the FMI state and
    time. :meth:`_set_fmu_state` refuses, with fmi2Error and a message, anything but a
    state of this FMU whose every value the instance could hold: the structure and types
    of its own state, finite numbers only, Reals within their lower bounds, a known FMI
    state and a finite time; the instance then keeps its own state.
    """

    @property
    def fmu_guid(self) -> str:
        """This FMU's GUID, from resources/guid.txt or modelDescription.xml ("" if neither)."""
        guid = getattr(self, "_fmu_guid", None)
        if guid is None:
            guid = ""
            if self.resources is not None:
                try:            # baked by the build; the XML where a host extracted it
                    guid = (Path(self.resources) / "guid.txt").read_text().strip()
                except OSError:
                    try:
                        md = parse_xml(Path(self.resources).parent / "modelDescription.xml")
                        guid = md.getroot().get("guid", "")
                    except (OSError, ParseError):
                        pass
            self._fmu_guid = guid
        return guid

    def _state_tree(self) -> dict:
        if self._params_changed:
            with np.errstate(all="ignore"):
                self._refresh("fmi2GetFMUstate")  # the internal objects exist only now
        others = {v.attr: getattr(self, v.attr) for v in self.variables.others.values()}
        internal = (None if self.error_message is not None
                    else copy.deepcopy(self.internal_state()))
        return {"real": self.real.copy(), "others": others, "internal": internal,
                "flags": [self.error_message, self.initialised],
                "clock": [self._fmi_state, float(self._time)]}

    def _get_fmu_state(self):
        return {"model": type(self).__name__, "guid": self.fmu_guid, "tree": self._state_tree()}

    def _set_fmu_state(self, state):
        try:
            tree, snapshot = self._check_state(state)
        except StateFormatError as exc:
            return self.refuse(f"setFMUstate: state refused: {exc}; the instance keeps its "
                               "own state")
        except Exception as exc:  # noqa: BLE001 - crafted content of any shape
            return self.refuse(f"setFMUstate: state refused: malformed state "
                               f"({type(exc).__name__}: {short_repr(str(exc), 200)}); the "
                               "instance keeps its own state")
        try:
            with np.errstate(all="ignore"):
                self._apply_tree(tree)
        except Exception as exc:  # noqa: BLE001 - a state that does not fit, whatever breaks
            self._apply_tree(snapshot)
            return self.refuse(f"setFMUstate: state refused: it does not fit this instance "
                               f"({type(exc).__name__}: {exc}); the instance keeps its own "
                               "state")

    def _check_state(self, state) -> tuple[dict, dict]:
        """The state's tree and this instance's own, or StateFormatError."""
        own = type(self).__name__
        if not isinstance(state, dict):
            raise StateFormatError("not an FMU state")
        if "invalid" in state:
            raise StateFormatError(state["invalid"])
        if not self.fmu_guid:
            raise StateFormatError("this FMU's GUID cannot be read from its "
                                   "modelDescription.xml, so no state can be checked")
        if state.get("model") != own or state.get("guid") != self.fmu_guid:
            raise StateFormatError(
                f"it is a state of {short_repr(state.get('model'))} (GUID "
                f"{short_repr(state.get('guid'))}), not of {own!r} (GUID {self.fmu_guid!r})")
        tree = state["tree"]
        snapshot = self._state_tree()
        check_like(tree, snapshot)
        internal = snapshot["internal"]
        if internal is None and tree["internal"] is not None:
            # this instance failed: its own internal state is the template all the same
            try:
                internal = copy.deepcopy(self.internal_state())
            except Exception:  # noqa: BLE001 - failed before its internal objects existed
                raise StateFormatError("this instance failed before its internal state "
                                       "existed, so the state's cannot be checked; call "
                                       "fmi2Reset first") from None
            check_like(tree["internal"], internal, "state.internal")
        self._check_values(tree)
        return tree, snapshot

    def _check_values(self, tree) -> None:
        """What the structure check cannot see: the values a valid state can hold."""
        err, initialised = tree["flags"]
        if not (err is None or isinstance(err, str)) or not isinstance(initialised, bool):
            raise StateFormatError("malformed flags")
        word, t = tree["clock"]
        if not isinstance(word, str) or word not in self._STATE_WORDS:
            raise StateFormatError(f"unknown FMI state {short_repr(word)}")
        finite = isinstance(t, (int, float)) and not isinstance(t, bool)
        if finite:
            try:
                finite = math.isfinite(t)
            except OverflowError:                  # an int beyond any double
                finite = False
        if not finite:
            raise StateFormatError(f"time {short_repr(t)} is not a finite number")
        if err is None and tree["internal"] is None:
            raise StateFormatError("a state without an error has no internal state")
        real = tree["real"]
        if not np.isfinite(real).all():
            k = int(np.argmax(~np.isfinite(real)))
            raise StateFormatError(f"a Real value is not finite ({self.variables.real_name(k)} = "
                                   f"{float(real[k])!r})")
        msg = self.variables_out_of_range(real)
        if msg is not None:
            raise StateFormatError(msg)
        bad = nonfinite(tree["internal"], "state.internal")
        if bad is not None:
            raise StateFormatError(f"{bad} is not finite")
        for name, var in self.variables.others.items():
            msg = self.check_other(name, tree["others"][var.attr])
            if msg is not None:
                raise StateFormatError(msg)

    def _apply_tree(self, tree) -> None:
        self.withdraw_program()       # published again after the next step in Python
        self.real[:] = tree["real"]
        for attr, value in tree["others"].items():
            setattr(self, attr, value)      # valid when the state was taken
        self.error_message, self.initialised = tree["flags"]
        self._fmi_state, self._time = tree["clock"][0], float(tree["clock"][1])
        self._fast_in[:] = 0 if self._fmi_state == "terminated" else self._fast_in_all
        self._params_changed = False
        msg = self.apply_parameters()
        if msg is not None:
            raise StateFormatError(msg)
        if tree["internal"] is not None and self.error_message is None:
            self.set_internal_state(copy.deepcopy(tree["internal"]))
        self._stale = True

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if "invalid" in state:          # refused bytes serialise as they came: never raise
            return state.get("bytes", b"")
        return encode_state(state["model"], state["guid"], state["tree"])

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        # called on the class, without an instance: never raise (that would be fmi2Fatal);
        # bytes that do not decode are refused when the host sets the state
        try:
            model, guid, tree = decode_state(data)
        except StateFormatError as exc:
            return {"invalid": str(exc), "bytes": bytes(data)}
        except Exception as exc:  # noqa: BLE001 - any malformation of foreign bytes
            return {"invalid": f"corrupt FMU state ({type(exc).__name__})",
                    "bytes": bytes(data)}
        return {"model": model, "guid": guid, "tree": tree}
