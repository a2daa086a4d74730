"""The bench's verdict rows: a check per requirement, declared before its run so none is lost."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.parameters import AXES

__all__ = ["Check", "Rows", "pose_text", "POSE_LIMIT_UNIT", "unit_of"]

BOUNDED = "bounded"

#: How a limit on any pose DoF is stated: m for the translations, rad for the rotations.
POSE_LIMIT_UNIT = "m (x, y, z) or rad (phi)"


def unit_of(axis: str) -> str:
    """``m`` for x, y, z and ``rad`` for phi_x, phi_y, phi_z.

    Parameters
    ----------
    axis : str
        A pose DoF.
    """
    return "rad" if axis.startswith("phi") else "m"


def pose_text(P, axes=AXES) -> tuple[float, str]:
    """The largest magnitude of the columns ``P`` and how to state it: the value with its
    unit and axis (``2.17e-05 m (z)``).

    Parameters
    ----------
    P : array_like, shape (n, len(axes))
        Pose columns.
    axes : sequence of str
        Their DoFs.
    """
    P = np.abs(np.asarray(P, float))
    if P.size == 0:
        return float("nan"), "no rows"
    j = int(np.argmax(np.nanmax(P, axis=0)))
    pk = float(P[:, j].max())
    return pk, f"{pk:.3g} {unit_of(axes[j])} ({axes[j]})"


@dataclass
class Check:
    """One requirement's verdict: ``passed`` is ``None`` when it cannot be judged (the
    controller lacks a signal it needs, or its run stopped or diverged first); ``value``
    then says why.

    Parameters
    ----------
    requirement : str
        What is checked.
    scenario : str
        In which scenario.
    value : str
        What was found, with its unit (or why it cannot be judged).
    limit : str
        What is required, with its unit.
    passed : bool or None
        The verdict; ``None``: not applicable.
    """

    requirement: str
    scenario: str
    value: str
    limit: str
    passed: bool | None

    @property
    def verdict(self) -> str:
        return "n/a" if self.passed is None else "pass" if self.passed else "FAIL"


class Rows:
    """A scenario's checks, declared up front: a row never set is "n/a" with the reason
    given to :meth:`close`, so every controller gets the same rows.

    Parameters
    ----------
    scenario : str
        The scenario's name, on every row.
    """

    def __init__(self, scenario: str):
        self.scenario = scenario
        self._rows: dict = {}

    def declare(self, key, requirement: str, limit: str) -> None:
        """A row to be judged (``key`` names it for :meth:`judge`)."""
        self._rows[key] = Check(requirement, self.scenario, "", limit, None)

    def judge(self, key, value: str, passed: bool | None) -> None:
        """Set a declared row's value and verdict (``None``: cannot be judged)."""
        row = self._rows[key]
        row.value, row.passed = value, (None if passed is None else bool(passed))

    def declare_bounded(self, req: dict, what: str = "") -> None:
        """The "stability: bounded pose" row (``what`` says over which runs)."""
        self.declare(BOUNDED, "stability: bounded pose" + (f" ({what})" if what else ""),
                     f"<= {req['stability']['max_pose']:g} {POSE_LIMIT_UNIT}")

    def judge_bounded(self, P, req: dict) -> None:
        """Judge the bounded-pose row from pose columns ``P``."""
        pk, text = pose_text(P)
        self.judge(BOUNDED, text, pk <= req["stability"]["max_pose"])

    def pending(self, key) -> bool:
        return self._rows[key].value == ""

    def close(self, reason: str) -> list[Check]:
        """Every row, the unset ones "n/a" with ``reason``."""
        for row in self._rows.values():
            if row.value == "":
                row.value, row.passed = reason, None
        return list(self._rows.values())
