"""Where the project's FMUs come from: the folder search, and building them when there are none."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from ..run.scenarios import FMU_SEARCH, PROJECT_FMUS, find_fmus, fmus_missing
from .paths import UsageError, can_be_made

__all__ = ["ensure_fmus", "build_fmus", "check_gains_file", "DEFAULT_FMUS", "FMU_RULE"]

#: Where FMUs are built when no folder is named and none is found.
DEFAULT_FMUS = Path(FMU_SEARCH[0])
#: The rule, as the help and the docs state it.
FMU_RULE = ("the project's FMUs are taken from --fmus DIR when given, else from $AVIS_FMUS "
            "when set, else from ./build/fmus if it holds all four, else from "
            "./demo-output/fmus if it holds all four (the demo's); with none found they are "
            "built into ./build/fmus (the design included, about 20 s), said first. A named "
            "folder that lacks them is built into, unless it holds other FMUs (a folder of "
            "one's own controller), which is refused")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def ensure_fmus(fmu_dir=None, controller_fmu=None, say=_say, gateway: bool = True) -> Path:
    """The folder of the project's FMUs (:data:`FMU_RULE`), built first if need be.

    Parameters
    ----------
    fmu_dir : str or Path, optional
        A folder named by the caller (``--fmus``).
    controller_fmu : str or Path, optional
        A controller FMU of the user's own: its folder is never built into.
    say : callable
        Where the announcement of a build goes (default: stderr).
    gateway : bool
        Build with the project's linux64 binary.
    """
    named = fmu_dir is not None or bool(os.environ.get("AVIS_FMUS"))
    folder = find_fmus(fmu_dir)
    if folder is None:
        folder = DEFAULT_FMUS
    missing = fmus_missing(folder, PROJECT_FMUS)
    if not missing:
        return folder
    if controller_fmu is not None and folder.is_dir() and \
            Path(controller_fmu).resolve().parent == folder.resolve():
        raise UsageError(f"--fmus {str(folder)!r} is the folder of the controller "
                         f"{Path(controller_fmu).name}, and it lacks the project's "
                         f"{', '.join(missing)}; name the project's folder of FMUs, or leave "
                         "--fmus out (build/fmus, demo-output/fmus, else built into "
                         "build/fmus)")
    others = sorted(p.name for p in folder.glob("*.fmu")
                    if p.stem not in PROJECT_FMUS) if folder.is_dir() else []
    if named and others:
        raise UsageError(f"--fmus {str(folder)!r} holds {', '.join(others)} but not the "
                         f"project's {', '.join(missing)}; --fmus names the folder of the "
                         "project's plant, source and controller FMUs (leave it out to use "
                         "build/fmus or demo-output/fmus, or name an empty folder to build "
                         "them there)")
    if not can_be_made(folder):
        raise UsageError(f"--fmus {str(folder)!r} lacks {', '.join(missing)} and cannot be "
                         "written to build them (permission denied); name a folder that "
                         "holds the FMUs, or one that can be written")
    say(f"no FMUs in {folder}{'' if named else ' (nor in ' + ', '.join(FMU_SEARCH[1:]) + ')'}"
        f": building them there, the LMI design first (about 20 s) ...")
    build_fmus(folder, None, gateway=gateway, only_missing=True, say=say)
    return folder


def check_gains_file(path) -> None:
    """Refuse a gains file that cannot be baked, before anything is built: not UTF-8
    JSON, not gain sets, or without a set the controller FMUs bake.

    Parameters
    ----------
    path : str or Path
        The gains.json.
    """
    from ..core.gains import load_gains
    from ..fmu.build import BAKED_GAINS

    path = Path(path)
    if not path.is_file():
        raise UsageError(f"--gains {str(path)!r} cannot be read: no such file")
    try:
        sets = load_gains(path)
    except ValueError as exc:
        raise UsageError(f"--gains {str(path)!r}: "
                         f"{str(exc).replace(f' {str(path)!r}', '')}") from None
    missing = [name for name, _ in BAKED_GAINS.values() if name not in sets]
    if missing:
        raise UsageError(f"--gains {str(path)!r} lacks the gain set(s) {missing} that the "
                         f"controller FMUs bake; it holds {sorted(sets)}, expected "
                         f"{sorted({n for n, _ in BAKED_GAINS.values()})} (as `cosim design` "
                         "writes)")


def build_fmus(out_dir, gains=None, gateway: bool = True, only_missing: bool = False,
               say=_say) -> list[Path]:
    """Build the four FMUs into ``out_dir`` from ``gains`` (a gains.json); with none,
    the LMI design runs first (said through ``say``) and its gains.json goes along.

    Parameters
    ----------
    out_dir : str or Path
        Folder of the FMUs.
    gains : str or Path, optional
        A gains.json (``cosim design``); by default the design is run first.
    gateway : bool
        Put the project's linux64 binary in.
    only_missing : bool
        Keep the FMUs if another process built all four meanwhile.
    say : callable
        Where the announcement of the design goes.
    """
    from ..fmu.build import build_all

    if gains is not None:
        check_gains_file(gains)
        return build_all(out_dir, gains, gateway=gateway, only_missing=only_missing)
    say("designing the gain sets (no --gains given) ...")
    from ..core.gains import save_gains
    from ..core.parameters import AvisParameters
    from ..design.synthesis import design_all
    sets, _ = design_all()
    with tempfile.TemporaryDirectory(prefix="avis_gains_") as tmp:
        path = save_gains(Path(tmp) / "gains.json", sets, AvisParameters().to_dict())
        return build_all(out_dir, path, gateway=gateway, only_missing=only_missing)
