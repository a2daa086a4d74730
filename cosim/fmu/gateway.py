"""Compile the FMUs' own linux64 binary (FMI over the Python C API) and put it in an FMU.

The binary's C sources are ``fmu_src/gateway/*.c`` with their headers; ``avis_abi.h``,
the contract with the slaves, is generated from :mod:`cosim.fmu.abi` into the build
folder first, so the binary cannot be compiled against another contract than the
slaves it is put next to.
"""

from __future__ import annotations

import contextlib
import functools
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path

from .abi import c_header
from .sources import GATEWAY_DIR

__all__ = ["compile_gateway", "compile_c", "install_gateway", "gateway_sources", "GLIBC_TARGET",
           "glibc_versions", "ABI_HEADER", "c_compilers", "GATEWAY_DIR"]

#: The generated header's name, as the C sources include it.
ABI_HEADER = "avis_abi.h"
#: The oldest glibc the binary must run on: the manylinux2014 baseline.
GLIBC_TARGET = (2, 17)


@contextlib.contextmanager
def _one_zig_at_a_time():
    """An exclusive lock, per user, on a file in the temporary folder (none where
    ``fcntl`` is missing: no zig compile there)."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    path = Path(tempfile.gettempdir()) / f"avis-cosim-zig-{os.getuid()}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)             # releases the lock


def _compilers() -> list[tuple[list[str], bool]]:
    """``(command, portable)`` candidates: zig's cc targeting glibc 2.17 first (the
    ``ziglang`` package), then ``$CC``, ``cc`` or ``gcc``, which link against the
    build machine's glibc."""
    out = []
    try:
        import ziglang  # noqa: F401 - only whether it is there
        target = f"x86_64-linux-gnu.{GLIBC_TARGET[0]}.{GLIBC_TARGET[1]}"
        out.append(([sys.executable, "-m", "ziglang", "cc", "-target", target], True))
    except ImportError:
        pass
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc:
        out.append(([cc], False))
    return out


def c_compilers() -> list[tuple[list[str], bool]]:
    """The C compilers found here, best first, as ``(command, portable)``: zig's cc for
    glibc 2.17 (the ``ziglang`` package), then ``$CC``, ``cc`` or ``gcc``."""
    return _compilers()


def gateway_sources() -> list[Path]:
    """The binary's C units, ``fmu_src/gateway/*.c``, sorted."""
    return sorted(GATEWAY_DIR.glob("*.c"))


def compile_c(sources, out: Path, shared_flags=(), portable_only: bool = False) -> Path | None:
    """Compile C ``sources`` with the generated ``avis_abi.h`` into the shared library
    ``out``; ``None`` (with a warning) when no compiler succeeds.

    Parameters
    ----------
    sources : sequence of Path
        The C files.
    out : Path
        The library to write; ``avis_abi.h`` is generated next to it.
    shared_flags : sequence of str
        More compiler flags.
    portable_only : bool
        Only zig's compiler for glibc 2.17 (else the system compiler after it).
    """
    import fmpy

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    (out.parent / ABI_HEADER).write_text(c_header())
    include = Path(fmpy.__file__).parent / "c-code"
    failures = []
    for cmd, portable in _compilers():
        if portable_only and not portable:
            continue
        # no FMA contraction: the native steps round as the Python path does, op by op;
        # no debug information and no symbol table (-s): they name the build folder and,
        # zig's, the path of the libc stubs as first compiled into zig's shared cache
        # (by whichever checkout, from whichever folder), and the same sources must give
        # the same bytes (install_gateway compares them); the exports stay
        full = cmd + ["-shared", "-fPIC", "-O2", "-g0", "-s", "-ffp-contract=off", "-Wall",
                      *shared_flags, f"-I{out.parent}", f"-I{GATEWAY_DIR}", f"-I{include}",
                      "-o", str(out), *map(str, sources), "-ldl", "-lm", "-lpthread"]
        if portable:
            # zig's shared cache can refuse a compile that races another zig process
            # (two builds, or test workers, at once): one zig compile at a time per
            # user, and once more, before falling back to a binary bound to this
            # machine's glibc (which would also differ from the other builds' bytes)
            with _one_zig_at_a_time():
                proc = subprocess.run(full, capture_output=True, text=True)
                if proc.returncode != 0:
                    proc = subprocess.run(full, capture_output=True, text=True)
        else:
            proc = subprocess.run(full, capture_output=True, text=True)
        if proc.returncode == 0:
            if not portable:
                warnings.warn("compiled the FMU binary with the system compiler: it needs "
                              "this machine's glibc or newer (install the 'ziglang' package "
                              "for a binary that runs on glibc 2.17)", stacklevel=2)
            return out
        failures.append(f"{' '.join(full)}: {proc.stderr.strip()[-1500:]}")
    warnings.warn("compiling the FMU binary failed (" + "; ".join(failures or ["no C compiler"])
                  + "); the FMUs keep pythonfmu's binary", stacklevel=2)
    return None


@functools.lru_cache(maxsize=1)
def compile_gateway() -> Path | None:
    """Compile the binary for linux64; ``None`` (with a warning) where that cannot be done.

    It exports the fmi2 functions alone (``-fvisibility=hidden``: the units' own
    functions stay inside the library)."""
    if not gateway_sources() or os.name != "posix" or sys.platform != "linux":
        warnings.warn("cannot compile the FMU binary here (linux only): the FMUs keep "
                      "pythonfmu's binary", stacklevel=2)
        return None
    out = Path(tempfile.mkdtemp(prefix="avis_gateway_")) / "gateway.so"
    return compile_c(gateway_sources(), out, ["-fvisibility=hidden"])


def glibc_versions(path) -> list[tuple[int, ...]]:
    """The ``GLIBC_x.y`` symbol versions an ELF file requires, sorted (``objdump -T``).

    Parameters
    ----------
    path : str or Path
        An ELF shared library.
    """
    import re
    proc = subprocess.run(["objdump", "-T", str(path)], capture_output=True, text=True,
                          check=True)
    found = {tuple(int(p) for p in m.split(".")) for m in
             re.findall(r"GLIBC_(\d+(?:\.\d+)+)", proc.stdout)}
    return sorted(found)


def install_gateway(fmu_path, identifier: str) -> bool:
    """Replace pythonfmu's ``binaries/linux64/<id>.so`` with this project's binary.

    The binary calls the FMU's Python slave through the Python C API itself, so
    pythonfmu's C++ library is not shipped for linux64. Idempotent: an FMU that
    has this binary already is left as it is. The binary to replace must be
    pythonfmu's or the project's of another build; anything else is refused with
    ``RuntimeError``.

    Parameters
    ----------
    fmu_path : str or Path
        The FMU, rewritten in place.
    identifier : str
        Its model identifier.
    """
    lib = compile_gateway()
    if lib is None:
        return False
    fmu_path = Path(fmu_path)
    target = f"binaries/linux64/{identifier}.so"
    ours = lib.read_bytes()
    with zipfile.ZipFile(fmu_path) as src:
        names = src.namelist()
        if target not in names:
            raise RuntimeError(f"{fmu_path} has no {target} to replace")
        current = src.read(target)
        if current == ours:
            return True
        # this project's binary of another build names itself in its messages
        if b"PySlaveInstance" not in current and b"avis binary" not in current:
            raise RuntimeError(f"{target} in {fmu_path} is neither pythonfmu's binary nor "
                               "this project's; refusing to replace it")
    tmp = fmu_path.with_suffix(f".fmu.{os.getpid()}.tmp")
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename != target:
                dst.writestr(item, src.read(item.filename))
        dst.writestr(target, ours)
    tmp.replace(fmu_path)
    return True
