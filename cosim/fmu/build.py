"""Build the FMUs: stage each pythonfmu script with its own copy of the numerical core."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from ..core.errors import CosimError
from ..core.gains import controller_parameters, read_gains
from ..core.parameters import AvisParameters
from .declare import BAKED_FILE
from .gateway import install_gateway
from .sources import FMU_SRC

__all__ = ["build_all", "build_fmu", "CORE_MODULES", "FMU_NAMES", "BAKED_GAINS",
           "FmuBuildError", "FMU_SRC"]

#: Modules of ``cosim`` bundled into every FMU: numpy/scipy only, no cvxpy or plotting.
CORE_MODULES = {"core": ("lazy", "errors", "parameters", "linalg", "program", "model",
                         "discretize", "gains", "plant", "control_law", "ground", "ground_base",
                         "ground_table", "ground_feed", "faults"),
                "fmu": ("abi", "state", "native", "snapshot", "description", "variables",
                        "access", "declare", "machine", "link", "interfaces", "slave")}
#: The four FMUs: model identifier -> (template script, module name)
FMU_NAMES = {
    "AvisPlant": ("avis_plant.py", "avis_plant"),
    "GroundVibration": ("ground_vibration.py", "ground_vibration"),
    "NoninteractingController": ("avis_controller.py", "noninteracting_controller"),
    "ItsController": ("avis_controller.py", "its_controller"),
}
#: The controller FMUs' baked gains: model identifier -> (gain set, ground feedforward).
BAKED_GAINS = {
    "NoninteractingController": ("noninteracting", True),
    "ItsController": ("its", False),
}


#: File in the FMU's resources naming the Python it was built with (read by the FMU's binary).
PYTHON_FILE = "python.txt"
#: File in the FMU's resources holding the FMU's GUID (read by the FMU's binary and the slave).
GUID_FILE = "guid.txt"


class FmuBuildError(CosimError, RuntimeError):
    """An FMU could not be built or does not validate."""


#: The slave class each shell in fmu_src defines.
SHELL_CLASSES = {"avis_plant.py": "AvisPlant", "ground_vibration.py": "GroundVibration",
                 "avis_controller.py": "AvisController"}

#: The bundle's __init__: ``core`` and ``fmu`` load as attributes, like cosim's.
_LAZY_INIT = '''
from .core.lazy import lazy_attributes

__getattr__, __dir__ = lazy_attributes(__name__)
'''

_ENTRY = '''"""{identifier}: pythonfmu's entry point; the slave is {module}_core.shell."""

import {module}_core.shell as _shell

# pythonfmu runs this file again in the module's namespace at every instantiation (with
# locals of their own), leaks a little for every class it finds there, and releases one
# reference to the namespace that it does not own. So: define the class once and hand
# the same class over again, name no other class here, and keep one more reference to
# the namespace per run.
_REFS = globals().setdefault("_REFS", [])
_REFS.append(globals())
try:
    {identifier} = globals()["{identifier}"]
except KeyError:
    class {identifier}(_shell.{shell}):
        """{identifier} (see {module}_core.shell.{shell})."""
'''


def _stage(identifier: str, baked: dict, stage: Path) -> tuple[Path, Path, Path]:
    """The FMU's files: a short entry script and ``<module>_core/`` with the numerical core
    and the shell. The entry script subclasses the shell's class under the model
    identifier (no text is replaced); the shell is imported here to check that class.
    pythonfmu's own binary executes the entry script again at every instantiation, so it
    only imports: the shell's class body runs once per process."""
    template, module = FMU_NAMES[identifier]
    shell = SHELL_CLASSES[template]
    text = (FMU_SRC / template).read_text()
    script = stage / f"{module}.py"
    script.write_text(_ENTRY.format(identifier=identifier, module=module, shell=shell))
    core = stage / f"{module}_core"
    core.mkdir()
    (core / "__init__.py").write_text(
        f'"""Numerical core of {identifier} (from cosim): core/ and fmu/ as in cosim."""\n'
        + _LAZY_INIT)
    package = Path(__file__).resolve().parent.parent
    for sub, names in CORE_MODULES.items():      # the same layout as in cosim
        (core / sub).mkdir()
        shutil.copy2(package / sub / "__init__.py", core / sub / "__init__.py")
        for name in names:
            shutil.copy2(package / sub / f"{name}.py", core / sub / f"{name}.py")
    (core / "shell.py").write_text(text)
    _check_shell(stage, module, shell, template)
    baked_path = stage / BAKED_FILE
    baked_path.write_text(json.dumps(baked, indent=1))
    # the Python the FMU was built with, for C hosts without one (the FMU's binary starts it)
    (stage / PYTHON_FILE).write_text(sys.executable + "\n")
    return script, core, baked_path


def _check_shell(stage: Path, module: str, shell: str, template: str) -> None:
    """The staged shell, imported, defines the slave class the entry script subclasses."""
    from pythonfmu import Fmi2Slave
    sys.path.insert(0, str(stage))
    try:
        cls = getattr(importlib.import_module(f"{module}_core.shell"), shell, None)
    finally:
        sys.path.remove(str(stage))
        _forget(module)
    if not (isinstance(cls, type) and issubclass(cls, Fmi2Slave)):
        raise FmuBuildError(f"fmu_src/{template} defines no Fmi2Slave subclass {shell!r}, "
                            "which the FMU's entry script subclasses")


def _forget(module: str) -> None:
    # the builder imports the script; drop it so a later load reads the FMU's own copy
    for name in list(sys.modules):
        if name == module or name.startswith(module + "_core"):
            del sys.modules[name]


def build_fmu(identifier: str, out_dir, baked: dict, gateway: bool = True) -> Path:
    """Build one FMU into ``out_dir`` and return its path.

    Parameters
    ----------
    identifier : str
        Model identifier, a key of :data:`FMU_NAMES`.
    out_dir : str or Path
        Where to write the FMU.
    baked : dict
        Values baked into ``resources/baked.json`` (parameters, gains).
    gateway : bool
        Put the project's linux64 binary in.
    """
    from pythonfmu import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    module = FMU_NAMES[identifier][1]
    with tempfile.TemporaryDirectory(prefix=f"avis_{module}_") as tmp:
        stage = Path(tmp)
        script, core, baked_path = _stage(identifier, baked, stage)
        try:
            path = FmuBuilder.build_FMU(script, dest=out_dir,
                                        project_files=[core, baked_path, stage / PYTHON_FILE],
                                        canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            _forget(module)
            importlib.invalidate_caches()
    path = Path(path)
    import zipfile
    with zipfile.ZipFile(path) as z:
        got = z.read("modelDescription.xml").decode()
    if f'modelIdentifier="{identifier}"' not in got:
        raise FmuBuildError(f"{path.name}: pythonfmu did not name the model {identifier!r}")
    _bake_guid(path)
    if gateway:
        install_gateway(path, identifier)
    return path


def _bake_guid(fmu: Path) -> None:
    """Copy the GUID pythonfmu wrote into modelDescription.xml to ``resources/guid.txt``:
    hosts that extract only binaries and resources (fmpy's simulate_fmu) leave the XML
    out, and the FMU's binary and the slave check GUIDs against it."""
    import xml.etree.ElementTree as ET
    import zipfile
    with zipfile.ZipFile(fmu) as z:
        guid = ET.fromstring(z.read("modelDescription.xml")).get("guid")
    with zipfile.ZipFile(fmu, "a") as z:
        z.writestr(f"resources/{GUID_FILE}", guid + "\n")


def _controller_baked(g, params: dict, feedforward: bool) -> dict:
    """A controller FMU's baked.json: the gain set's parameters, and the model's."""
    baked = {k: v.tolist() if hasattr(v, "tolist") else v
             for k, v in controller_parameters(g, feedforward).items()}
    return {**baked, "params": params, "gain_set": g.name}


def build_all(out_dir, gains_path, gateway: bool = True,
              only_missing: bool = False) -> list[Path]:
    """Build the four FMUs, validate them, and return their paths.

    The FMUs are built in a private folder inside ``out_dir`` and renamed into
    place one by one, under a lock on ``out_dir/.build.lock``: two processes that
    build into the same folder at once (two first runs) serialise, and nobody sees
    a half-written FMU. ``only_missing`` returns the existing FMUs if all four are
    there once the lock is held.

    Parameters
    ----------
    out_dir : str or Path
        Folder of the FMUs (created if missing).
    gains_path : str or Path
        The gains.json to bake (``cosim design``; designing when there is none is the
        workflow's job: :func:`cosim.apps.fmus.build_fmus`).
    gateway : bool
        Put the project's linux64 binary in (default), not pythonfmu's.
    only_missing : bool
        Return the FMUs that exist if all four are there once the lock is held.
    """
    import fcntl

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        finals = [out_dir / f"{identifier}.fmu" for identifier in FMU_NAMES]
        if only_missing and all(p.exists() for p in finals):
            return finals
        stage = Path(tempfile.mkdtemp(prefix=".build-", dir=out_dir))
        try:
            paths = _build_all(stage, out_dir, gains_path, gateway)
            for path in paths + [stage / "gains.json"]:
                os.replace(path, out_dir / path.name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)
        return finals


def _build_all(stage: Path, out_dir: Path, gains_path, gateway: bool) -> list[Path]:
    from fmpy.validation import validate_fmu

    if gains_path is None:
        raise FmuBuildError("build_all needs a gains.json (cosim design writes one; "
                            "cosim.apps.fmus.build_fmus designs first when there is none)")
    gains, model = read_gains(gains_path)
    # refused here, not in pythonfmu
    params = AvisParameters.from_dict(model or AvisParameters().to_dict()).to_dict()
    # the FMU folder carries the gains it was built from
    shutil.copy2(gains_path, stage / "gains.json")
    for name, _ in BAKED_GAINS.values():
        if name not in gains:
            raise FmuBuildError(f"gain set {name!r} missing from {str(gains_path)!r}")
    baked = {"AvisPlant": {"params": params}, "GroundVibration": {}}
    baked.update({identifier: _controller_baked(gains[name], params, ff)
                  for identifier, (name, ff) in BAKED_GAINS.items()})
    paths = []
    for identifier in FMU_NAMES:
        path = build_fmu(identifier, stage, baked[identifier], gateway=gateway)
        problems = validate_fmu(str(path))
        if problems:
            raise FmuBuildError(f"{path.name} does not validate: " + "; ".join(problems))
        paths.append(path)
    return paths
