"""What a slave shares with the FMUs' C binary: its arrays, its flags, its published step program.

The binary asks for the arrays once per slave object (``_gateway_buffers``) and holds
them through the buffer protocol: each view keeps its array alive and forbids resizing
it, so the binary never reads memory that moved or was freed. The slave therefore
allocates every shared array once, in its constructor, and only writes into them in
place (the core objects keep their state in the native block's regions). The contract
(flag slots, header, opcodes) is :mod:`cosim.fmu.abi`.
"""

from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from . import abi
from .abi import FLAG_NATIVE, FLAG_READER, FLAG_STALE, N_FLAGS, ROW, ROWS, TIME
from .native import NativeBlock, ProgramError

__all__ = ["NativeLink"]

#: Values a reset restores by assignment: the FMI state, flags, times, the other
#: variables, the ``None`` of the core objects before parameters are applied.
_PLAIN = (type(None), bool, int, float, str, bytes)


class NativeLink:
    """Mixin of :class:`~cosim.fmu.slave.ArraySlave`: the flags, the native block, the
    hand-over of the arrays, and publishing and withdrawing the step program."""

    #: The regions of the native block (the core object's ``PROGRAM_REGIONS``); empty: no
    #: native steps.
    native_regions: dict = {}

    def _link_init(self) -> None:
        # the native block first: it holds the time, which everything after may set
        self.native = NativeBlock(self.native_regions)
        self._flags = np.zeros(N_FLAGS, dtype=np.int64)
        self._flags[FLAG_STALE] = 1
        self._program_refused = False
        #: The value ranges a program names: ``{name: slice}``, set by the subclass.
        self.native_values: dict = {}

    @property
    def _time(self) -> float:
        """The time of the next communication point, in the native block (the C binary
        advances it when it runs a step)."""
        return float(self.native.block[TIME])

    @_time.setter
    def _time(self, value: float) -> None:
        self.native.block[TIME] = value

    @property
    def _stale(self) -> bool:
        return bool(self._flags[FLAG_STALE])

    @_stale.setter
    def _stale(self, value: bool) -> None:
        self._flags[FLAG_STALE] = 1 if value else 0

    def _gateway_buffers(self, binary_abi: str):
        """The arrays the FMU's binary shares (in the order of :data:`abi.BUFFERS`), or None,
        with a warning, when the binary was built for another contract.

        The binary then serves fmi2SetReal of finite Real inputs and fmi2GetReal of fresh
        values from this memory without entering Python, and runs published programs;
        anything else (a non-finite value, a parameter, stale outputs, a step the program
        does not cover) comes here. Once it holds the views, it sets ``FLAG_READER``.

        Parameters
        ----------
        binary_abi : str
            The binary's :data:`abi.ABI`.
        """
        if binary_abi != abi.ABI:
            self.log(f"fmi2Instantiate: the FMU's binary was built for the contract "
                     f"{str(binary_abi)[:60]!r}, this slave for {abi.ABI!r}; the fast path "
                     "and native steps are off (every call goes to Python)",
                     Fmi2Status.warning)
            return None
        self._keep_fresh()
        return (self.real, self._ridx, self._fast_in, self._flags, self.native.block,
                self.native.code)

    #: Attributes a reset keeps although a fresh instance has them only later: caches of
    #: what cannot change while the FMU is loaded (its GUID).
    _RESET_KEEPS = frozenset({"_fmu_guid"})

    def _keep_fresh(self) -> None:
        """Remember the state right after construction, for :meth:`_reset_in_place`: the
        attributes' names and their plain values (a run replaces those; the objects a
        slave holds from construction on, it does not replace or change, but for the
        arrays) and the contents of the arrays the binary shares (a run writes into
        those)."""
        shared = (self.real, self._fast_in, self._flags, self.native.block, self.native.code)
        # an array of zero bits (the native block, after construction) is kept as None
        contents = tuple(None if not (a.view(np.int64) if a.dtype == np.float64 else a).any()
                         else a.copy() for a in shared)
        # the attributes: the names, and the values a run may replace (plain values: the
        # variables, the FMI state, the core objects' None); no reference to anything else
        # (tuples, not a dict or a set: small objects, which fragment no heap over many
        # instances)
        plain = tuple((k, v) for k, v in self.__dict__.items() if isinstance(v, _PLAIN))
        self._fresh = (tuple(self.__dict__), plain, contents)

    def _reset_in_place(self) -> bool:
        """fmi2Reset without a new slave: the state right after construction again (the
        values, the parameters, the other variables, the FMI state machine, the native
        block and program, the flags but ``FLAG_READER``), in the same arrays the binary
        holds; what a run added (the core objects, caches) is dropped. False when the
        state after construction was not kept (the binary then creates the slave again).
        """
        fresh = getattr(self, "_fresh", None)
        if fresh is None:
            return False
        names, plain, contents = fresh
        shared = (self.real, self._fast_in, self._flags, self.native.block, self.native.code)
        reader = int(self._flags[FLAG_READER])
        keep = self._RESET_KEEPS | {"_fresh"}
        for k in [k for k in self.__dict__ if k not in names and k not in keep]:
            del self.__dict__[k]
        self.__dict__.update(plain)
        for a, c in zip(shared, contents, strict=True):
            a[:] = 0 if c is None else c
        self._flags[FLAG_READER] = reader
        return True

    def withdraw_program(self) -> None:
        """Withdraw the published program: the next step runs in Python."""
        self._flags[FLAG_NATIVE] = 0
        self.native.clear()

    def _publish_program(self, h: float) -> None:
        """Publish the step program for steps of ``h``, if the slave has one now.

        Without a reader of the arrays (pythonfmu's binary, or in-process) nobody runs a
        program, and none is built. A program that cannot be placed (it fails the
        checker of :mod:`cosim.fmu.native`) or does not store every output (the binary
        takes the outputs as fresh after it) is refused with a warning, once: this
        instance then runs every step in Python, as the binary does with a program it
        refuses.
        """
        self.withdraw_program()
        if not (self.native_regions and self.native_step and self._flags[FLAG_READER]
                and self.error_message is None and not self._program_refused):
            return
        program = self.native_program(h)
        if program is None:
            return
        try:
            placed = self.native.place(program, self.native_values, self.real.size)
            out = self.variables.outputs
            if not set(range(out.start, out.stop)) <= placed.stores:
                raise ProgramError("it does not store every output")
        except ProgramError as exc:
            self.native.clear()
            self._program_refused = True
            self.log(f"native step program refused: {exc}; this instance runs every step "
                     "in Python", Fmi2Status.warning)
            return
        if program.cursor is not None:        # the stream it brought: its row, its rows
            self.native.block[ROW], self.native.block[ROWS] = program.cursor
        self.native.commit(placed, program.step, program.rtol, program.h_max,
                           program.start_before, program.end_before)
        self._flags[FLAG_NATIVE] = 1

    def native_program(self, h: float):
        """The core's step program for steps of ``h``
        (:class:`~cosim.core.program.StepProgram`), or None when the next step needs
        Python (a feature the program does not cover is on).

        Parameters
        ----------
        h : float
            The step size [s].
        """
        return None
