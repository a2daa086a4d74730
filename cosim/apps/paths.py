"""Usage checks of the files and folders a job writes, done before anything runs."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..core.errors import CosimError

__all__ = ["UsageError", "can_create_in", "can_be_made", "writable_file", "writable_dir",
           "fmu_folder_arg"]


class UsageError(CosimError, ValueError):
    """An option or argument has a value the job cannot use (the command line's exit 2)."""


def can_create_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder``: tried, since permission bits and
    ``os.access`` do not tell for root, read-only mounts or pseudo file systems.

    Parameters
    ----------
    folder : Path
        An existing folder.
    """
    try:
        fd, name = tempfile.mkstemp(prefix=".avis-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


def _can_open_for_writing(path: Path) -> bool:
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_APPEND))   # changes nothing
    except OSError:
        return False
    return True


def _existing_ancestor(path: Path, option: str | None = None) -> Path:
    """The nearest folder of ``path`` that exists (``path`` itself when it does);
    with ``option``, a file found there instead is refused."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if option is not None and not probe.is_dir():
        raise UsageError(f"{option} {str(path)!r}: {str(probe)!r} is a file, not a folder")
    return probe


def can_be_made(folder) -> bool:
    """Whether ``folder`` exists or can be created, and a file can be created in it.

    Parameters
    ----------
    folder : str or Path
        A folder.
    """
    base = _existing_ancestor(Path(folder))
    return base.is_dir() and can_create_in(base)


def writable_file(path, option: str) -> Path:
    """Refuse, before any run, an output file that cannot be written. Missing folders
    on its path are fine (the writer creates them) if they can be created.

    Parameters
    ----------
    path : str or Path
        The file.
    option : str
        The option that named it, for the message.
    """
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{option} {str(path)!r} is a folder; expected a file name")
    base = _existing_ancestor(path.parent if str(path.parent) else Path("."), option)
    if not can_create_in(base) or (path.exists() and not _can_open_for_writing(path)):
        raise UsageError(f"{option} {str(path)!r} cannot be written (permission denied)")
    return path


def writable_dir(path, option: str) -> Path:
    """Refuse an output folder that exists as a file or cannot be written.

    Parameters
    ----------
    path : str or Path
        The folder.
    option : str
        The option that named it, for the message.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {str(path)!r} is a file; expected a folder")
    if not can_create_in(_existing_ancestor(path, option)):
        raise UsageError(f"{option} {str(path)!r} cannot be written (permission denied)")
    return path


def fmu_folder_arg(path, option: str = "--fmus") -> None:
    """Refuse an FMU folder that is a file.

    Parameters
    ----------
    path : str or Path, optional
        The folder (``None``: the default search).
    option : str
        The option that named it.
    """
    if path is not None and Path(path).exists() and not Path(path).is_dir():
        raise UsageError(f"{option} {str(path)!r} is a file; expected the folder of the FMUs")
    return path
