"""Step programs as plain data: a core object's linear step, for the FMUs' C binary to run.

A core object whose next step is purely linear (:class:`~cosim.core.plant.Plant`,
:class:`~cosim.core.control_law.SampledController`, ideal
:class:`~cosim.core.ground.Steps`) describes it with :class:`StepProgram`: a few vector
operations over *regions* of its native block (its state buffer, workspace and the
matrices it steps with), *value ranges* of its FMU (inputs and outputs) and the block's
header *slots* (``H``, the step size; ``TIME``, the time after the step). The program
uses the object's own matrices and the summation order of
:func:`~cosim.core.linalg.ordered_matvec`, so running it gives the object's next step
bit for bit. Nothing here knows numbers of the binary's: the FMU side
(:mod:`cosim.fmu.native`) lays the regions out, turns the names into offsets and the
operation names into opcodes (:mod:`cosim.fmu.abi`), and checks the result.

Operations, by name, with their fields (see :data:`cosim.fmu.abi.OPS`)::

    COPY dst src n          LOAD dst v n          STORE v src n
    GEMV dst mat src rows cols                    ADD/SUB dst a b n
    SCALE dst src n s       TABLE dst thr m rows n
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
    the step).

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
    """

    ops: tuple
    constants: dict
    step: float
    rtol: float = 0.0
    h_max: float = np.inf
