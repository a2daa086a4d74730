"""The bench's interface as text: the Markdown reference (``--print-interface``, the same as
docs/interface.md) and the mapping template (``--template``)."""

from __future__ import annotations

import numpy as np

from ..core.parameters import ACTUATORS, AXES, SENSORS_D, SENSORS_S
from .bench_interface import GROUPS, SIGNALS, detect_variant

__all__ = ["mapping_template", "interface_text", "nominal_model_text"]


def mapping_template(md=None, variant: str = "auto") -> str:
    """A mapping file to fill in for one variant: its required signals, the ground
    signals and the references, with the controller's variable where ``md`` has one by
    our name, else ``<name>`` to replace.

    Parameters
    ----------
    md : fmpy ModelDescription, optional
        A controller's model description, whose names are used where they match.
    variant : str
        ``sensors``, ``modal`` or ``auto`` (the controller's variant when ``md`` is given,
        else ``sensors``).
    """
    if variant not in ("auto", "sensors", "modal"):
        raise ValueError(f"variant {variant!r}; expected auto, sensors or modal")
    if variant == "auto":
        variant = detect_variant(md) if md is not None else "sensors"
    names = {v.name for v in md.modelVariables} if md is not None else set()
    lines = [f"# Mapping of the bench's signals to the controller's variables: variant "
             f"{variant}.",
             "# scale: the controller's units per ours (1000 for mm, -1 for a reversed "
             "sensor, 0.001 for kN);",
             "# the controller reads scale * value; its outputs are divided by scale.",
             "# Ground signals and references are optional: delete the lines the "
             "controller does not have.",
             "# Replace each <name> by the controller's variable; a name that matches "
             "nothing is refused.", "", "[signals]"]
    group = None
    for sig, (_, unit, g, meaning) in SIGNALS.items():
        if g not in GROUPS[variant]:
            continue
        if g != group:
            lines += ["", f"# {g}"]
            group = g
        guess = sig if (not names or sig in names) else f"<{sig}>"
        lines.append(f'{sig} = {{ name = "{guess}", scale = 1.0 }}   # [{unit}] {meaning}')
    return "\n".join(lines) + "\n"


def _matrix(name: str, A, rows, cols) -> list[str]:
    out = [f"**{name}**", "", "| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    out += [f"| {r} | " + " | ".join(f"{v + 0.0:.6g}" for v in row) + " |"
            for r, row in zip(rows, np.asarray(A), strict=True)]
    return out + [""]


def nominal_model_text(params=None) -> list[str]:
    """The nominal M, K, D, Ba and R in SI units, as Markdown lines.

    Parameters
    ----------
    params : AvisParameters, optional
        The table (default: Table 1).
    """
    from ..core.model import AvisModel
    from ..core.parameters import AvisParameters
    m = AvisModel(AvisParameters() if params is None else params)
    lines = ["## Nominal model (default table)", "",
             "For a controller designed on the model: `M ddq + D (dq - dq_b) + K (q - q_b) = "
             "Ba f`, `d = R q`, `s = R dq`, with the pose `q = (x, y, z, phi_x, phi_y, "
             "phi_z)` and the ground pose `q_b`. SI units: a row of `M`, `K`, `D` or `Ba` "
             "is a force [N] for x, y, z and a torque [N.m] for phi; so `M` is in kg and "
             "kg.m^2, `K` in N/m, N/rad, N.m/m and N.m/rad, `D` in the same per second, "
             "`Ba` in N/N and N.m/N (lever arms, m), `R` in m/m and m/rad. The plant FMU's "
             "parameters change them; `cosim.core.model.AvisModel` computes them for any "
             "parameters.", ""]
    lines += _matrix("M", m.M, AXES, AXES)
    lines += _matrix("K", m.K, AXES, AXES)
    lines += _matrix("D", m.D, AXES, AXES)
    lines += _matrix("Ba", m.Ba, AXES, ACTUATORS)
    lines += _matrix("R (displacement sensors; the velocity sensors s_* use the same R)",
                     m.R, SENSORS_D, AXES)
    return lines


def interface_text(params=None) -> str:
    """The interface as Markdown: frame and sign conventions, positions, every signal,
    the two variants and the mapping file (``cosim bench --print-interface``).

    Parameters
    ----------
    params : AvisParameters, optional
        The table whose positions are listed (default: Table 1).
    """
    from ..core.parameters import AvisParameters
    p = AvisParameters() if params is None else params
    act, sen = p.actuator_positions, p.sensor_positions
    lines = [
        "## Frame, units and signs", "",
        "- Frame: x, y horizontal, z up, origin at the top plate's centre of mass; "
        "rotations phi_x, phi_y, phi_z right-handed about x, y, z. SI units: m, rad, "
        "m/s, rad/s, N, N.m.",
        "- A sensor measures the top plate's motion (inertial frame, from the rest "
        "position) along its axis (+x, +y or +z) at its point: d = R q for the plate's "
        "pose q (Eq. A4), positive when the plate moves towards +axis; s = R dq for "
        "the rate.",
        "- An actuator force acts on the top plate along +axis at its point: a positive "
        "f_z pushes the plate up.",
        "- Ground signals are the bottom plate's pose and rate in the same frame.",
        "- References are pose set points of the top plate; the integral action "
        "tracks them.", "",
        "## Positions (default table)", "",
        "| actuator | point [m] | axis | sensors (d, s) | point [m] |",
        "|---|---|---|---|---|"]
    axis = "xxyyzzzz"
    for i, (a, d, s) in enumerate(zip(ACTUATORS, SENSORS_D, SENSORS_S, strict=True)):
        pa = ", ".join(f"{v:+.3f}" for v in act[i])
        ps = ", ".join(f"{v:+.3f}" for v in sen[i])
        lines.append(f"| {a} | ({pa}) | +{axis[i]} | {d}, {s} | ({ps}) |")
    lines += ["", "By default each sensor sits at its actuator (the paper gives no sensor "
              "offsets); the plant FMU's dL_* parameters move them.", "",
              "## Signals", "",
              "| signal | controller | unit | group | meaning |", "|---|---|---|---|---|"]
    for sig, (direction, unit, group, meaning) in SIGNALS.items():
        lines.append(f"| `{sig}` | {direction} | {unit} | {group} | {meaning} |")
    lines += [
        "", "## Variants", "",
        "- **sensors** (the default): the controller reads the sixteen sensors `d_*`, "
        "`s_*` and writes the eight actuator forces `f_x1` ... `f_z4`. Required.",
        "- **modal**: the controller reads the pose and rate `x` ... `omega_z` and "
        "writes the generalised forces and torques `f_x` ... `tau_z`. The bench forms "
        "the pose and rate from the sensors by R⁺ (R⁺ d, R⁺ s) and the actuator forces "
        "by Ba⁺ (f = Ba⁺ U), so a controller designed in the paper's coordinates "
        "needs no knowledge of the layout. Required.",
        "- Either variant may read the ground signals (feedforward) and the references; "
        "both are optional. The bench connects what the controller has and lists what "
        "it does not use; a requirement that needs a missing signal (the positioning "
        "step needs `r_x`) is reported as not applicable.",
        "- The bench detects the variant from the controller's variables, or takes "
        "`--interface sensors|modal`.", "",
        "## Mapping file", "",
        "`cosim bench CONTROLLER.fmu --map map.toml` maps the controller's own names and "
        "units to the interface; `cosim bench --print-interface --template map.toml "
        "[CONTROLLER.fmu] [--interface sensors|modal]` writes a template for one variant "
        "(the controller's, when it is given), with the controller's names where they "
        "match ours and `<name>` placeholders elsewhere:", "",
        "```toml", "[signals]",
        'd_x1 = { name = "pos_x1_mm", scale = 1000.0 }   # the controller reads mm',
        'd_z3 = { name = "gap_z3", scale = -1.0 }        # a sensor mounted reversed',
        'f_x1 = { name = "F1_kN", scale = 0.001 }        # the controller writes kN',
        "```", "",
        "`scale` is the controller's units per ours: the controller reads `scale * value` "
        "and its outputs are divided by `scale`. `name` defaults to the signal's own "
        "name. The interface check runs after the mapping, and the report shows the "
        "mapping used. A name in the mapping that matches nothing, on either side, is "
        "refused with the closest name as a suggestion (exit code 2).", ""]
    lines += nominal_model_text(p)
    return "\n".join(lines)
