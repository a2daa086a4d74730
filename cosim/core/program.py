"""Step programs as plain data: a core object's linear step, for the FMUs' C binary to run.

A core object whose next step needs no Python (:class:`~cosim.core.plant.Plant`,
:class:`~cosim.core.control_law.SampledController`, the ground signals) describes it
with :class:`StepProgram`: a few vector operations over *regions* of its native block
(its state buffer, workspace and the matrices it steps with), *value ranges* of its FMU
(inputs and outputs) and the block's header *slots* (``H``, the step size; ``TIME``, the
time after the step). What is not linear comes from a *stream*: a block of rows, one per
point, that Python fills ahead (sensor noise drawn from the generator in its order, a
ground signal evaluated at the coming times), read by ``STREAM`` (row ``ROW``, which the
step advances) or ``STREAM_AT`` (the row only if it is keyed by the time after the
step); a step whose row is not filled goes to Python, which refills. Switches at a
time (a fault that starts, a payload added) are limits on the steps the program
accepts (``start_before``, ``end_before``): the step that crosses one runs in Python,
which then publishes the program of what follows. The program uses the object's own
matrices and the summation order of :func:`~cosim.core.linalg.ordered_matvec`, so
running it gives the object's next step bit for bit. Nothing here knows numbers of the
binary's: the FMU side (:mod:`cosim.fmu.native`) lays the regions out, turns the names
into offsets and the operation names into opcodes (:mod:`cosim.fmu.abi`), and checks the
result.

Operations, by name, with their fields (see :data:`cosim.fmu.abi.OPS`)::

    COPY dst src n          LOAD dst v n          STORE v src n
    GEMV dst mat src rows cols                    ADD/SUB/MUL dst a b n
    SCALE dst src n s       TABLE dst thr m rows n
    CLIP dst src n lo hi    SELECT dst mask src n
    STREAM dst rows n cap   STREAM_AT dst keys rows n cap
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Ref", "StepProgram", "region", "value", "slot"]


class Ref(NamedTuple):
    """An offset by name: ``kind`` (``"block"``, ``"value"`` or ``"slot"``), the name of the
    region, value range or header slot, and an element offset inside it.

    Parameters
    ----------
    kind : str
        What ``name`` names.
    name : str
        The region, value range or slot.
    offset : int
        Elements past its start.
    """

    kind: str
    name: str
    offset: int = 0

    def at(self, k: int) -> Ref:
        """The same range, ``k`` elements further.

        Parameters
        ----------
        k : int
            Elements to skip.
        """
        return Ref(self.kind, self.name, self.offset + int(k))


def region(name: str, offset: int = 0) -> Ref:
    """A region of the native block.

    Parameters
    ----------
    name : str
        The region (a key of the core object's ``PROGRAM_REGIONS``).
    offset : int
        Elements past its start.
    """
    return Ref("block", name, int(offset))


def value(name: str, offset: int = 0) -> Ref:
    """A range of the FMU's value array (a key of the core object's ``PROGRAM_VALUES``).

    Parameters
    ----------
    name : str
        The range.
    offset : int
        Elements past its start.
    """
    return Ref("value", name, int(offset))


def slot(name: str) -> Ref:
    """A slot of the block's header: ``"H"`` (the step size) or ``"TIME"`` (the time after
    the step), for instance.

    Parameters
    ----------
    name : str
        The slot.
    """
    return Ref("slot", name)


class StepProgram(NamedTuple):
    """A linear step as plain data.

    Parameters
    ----------
    ops : tuple of tuple
        ``(name, field, ...)`` per operation; a field is a :class:`Ref` or a count.
    constants : dict of str to numpy.ndarray
        Values to write into regions before the program runs (a matrix row-major).
    step : float
        The step size it was built for [s].
    rtol : float
        Steps ``h`` with ``|h - step| <= rtol * step`` run it (``inf``: any step).
    h_max : float
        The largest step that runs it [s].
    start_before : float
        Steps that start at ``t < start_before`` run it [s] (``inf``: any).
    end_before : float
        Steps that end at ``t + h < end_before`` run it [s] (``inf``: any).
    cursor : (int, int), optional
        The stream's row of the current point and its rows filled, to set with the
        program (its rows are among the constants); None: the object keeps its stream's
        cursor itself (or has no stream).
    """

    ops: tuple
    constants: dict
    step: float
    rtol: float = 0.0
    h_max: float = np.inf
    start_before: float = np.inf
    end_before: float = np.inf
    cursor: tuple | None = None
