"""Compile the FMI status gateway and put it in front of pythonfmu's binary in an FMU."""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import tempfile
import warnings
import zipfile
from pathlib import Path

from .fmu_build import FMU_SRC

__all__ = ["compile_gateway", "install_gateway", "GATEWAY_SOURCE"]

GATEWAY_SOURCE = FMU_SRC / "gateway" / "fmi2_gateway.c"


@functools.lru_cache(maxsize=1)
def compile_gateway() -> Path | None:
    """Compile the gateway for linux64; ``None`` (with a warning) where that cannot be done."""
    import fmpy

    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None or not GATEWAY_SOURCE.exists() or os.name != "posix":
        warnings.warn("no C compiler: the FMUs keep pythonfmu's binary, so bad input gives "
                      "fmi2Discard at the next doStep instead of fmi2Error", stacklevel=2)
        return None
    out = Path(tempfile.mkdtemp(prefix="avis_gateway_")) / "gateway.so"
    include = Path(fmpy.__file__).parent / "c-code"
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", f"-I{include}", "-o", str(out),
           str(GATEWAY_SOURCE), "-ldl", "-lm", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        warnings.warn(f"compiling the FMI status gateway failed ({' '.join(cmd)}): "
                      f"{proc.stderr.strip()}; the FMUs keep pythonfmu's binary",
                      stacklevel=2)
        return None
    return out


def install_gateway(fmu_path, identifier: str) -> bool:
    """Rename ``binaries/linux64/<id>.so`` to ``<id>_pythonfmu.so`` and add the gateway.

    Idempotent: an FMU that has the gateway already is left as it is. The binary to
    rename must be pythonfmu's; anything else is refused with ``RuntimeError``.
    """
    lib = compile_gateway()
    if lib is None:
        return False
    fmu_path = Path(fmu_path)
    target = f"binaries/linux64/{identifier}.so"
    renamed = f"binaries/linux64/{identifier}_pythonfmu.so"
    with zipfile.ZipFile(fmu_path) as src:
        names = src.namelist()
        if renamed in names:
            return True
        if target not in names:
            raise RuntimeError(f"{fmu_path} has no {target} to put the gateway in front of")
        if b"PySlaveInstance" not in src.read(target):
            raise RuntimeError(f"{target} in {fmu_path} is not pythonfmu's binary; "
                               "refusing to rename it")
    tmp = fmu_path.with_suffix(f".fmu.{os.getpid()}.tmp")
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == target:
                dst.writestr(renamed, data)
            else:
                dst.writestr(item, data)
        dst.write(lib, target)
    tmp.replace(fmu_path)
    return True
