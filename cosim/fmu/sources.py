"""Where the FMUs' sources are: the slave shells and their binary's C, in a checkout or a wheel."""

from __future__ import annotations

from pathlib import Path

__all__ = ["FMU_SRC", "GATEWAY_DIR"]


def _fmu_src() -> Path:
    """``fmu_src/`` in a checkout, the package data ``cosim/_fmu_src`` in an installed wheel."""
    package = Path(__file__).resolve().parent.parent
    for folder in (package.parent / "fmu_src", package / "_fmu_src"):
        if (folder / "avis_plant.py").is_file():
            return folder
    return package.parent / "fmu_src"          # named in the error that follows


#: The slave shells (``avis_plant.py`` ...) and the binary's C sources (``gateway/``).
FMU_SRC = _fmu_src()
#: The C sources of the FMUs' binary (``*.c`` and their headers).
GATEWAY_DIR = FMU_SRC / "gateway"
