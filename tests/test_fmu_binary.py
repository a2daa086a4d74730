"""The FMUs' binary: the arrays it holds, the contract it checks, builds at once, flat memory."""

import zipfile

import pytest

from cosim.core.parameters import CONTROLLER_STEP

from .reference import rewrite_fmu
from .test_fmus import _open

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_the_slave_hands_its_arrays_to_the_binary(fmu_dir):
    """The binary takes the slave's arrays through the buffer protocol (no variable of the
    model description carries addresses); reads and writes through them agree with the
    Python path, and programs run natively."""
    with _open(fmu_dir, "AvisPlant") as p:
        assert [v.name for v in p.md.modelVariables if v.name.startswith("_")] == []
        assert p.md.modelVariables[0].name == "f_x1" and p.md.modelVariables[0].valueReference == 0
        y0 = p.get(["x", "d_x1"])
        p.fmu.setReal(p.vr(["f_x1", "x_b"]), [12.5, 0.001])      # served by the binary
        # no output depends on an input: the outputs stay fresh, the binary serves them
        assert p.get(["f_x1", "x_b"]) == [12.5, 0.001]
        assert p.get(["x", "d_x1"]) == y0
        p.fmu.doStep(0.0, 2.5e-4)                                 # Python: a new output
        p.fmu.doStep(2.5e-4, 2.5e-4)                              # native
        assert p.value("native_steps") == 1 and p.get(["x"])[0] > 0.0


def test_a_slave_of_another_contract_turns_the_fast_path_off(fmu_dir, tmp_path):
    """The binary hands the slave its contract's digest (cosim.fmu.abi.ABI): a slave of
    another contract refuses its arrays with a warning, and every call goes to Python,
    with the same values."""
    member = "resources/avis_plant_core/fmu/abi.py"
    dst = rewrite_fmu(fmu_dir / "AvisPlant.fmu", tmp_path / "AvisPlant.fmu", member,
                      lambda b: b.replace(b"CODE_VERSION = 3", b"CODE_VERSION = 4"))
    # a process of its own: in this one, the FMU's modules are loaded already
    code = f"""
from cosim.run.fmi import FmuInstance, fmi2Error
inst = FmuInstance({str(dst)!r}, "v2", {{}})
assert any("the FMU's binary was built for the contract 'avis-abi-" in m and
           "the fast path and native steps are off" in m for m in inst.messages(1)), \
    inst.messages(0)
inst.initialize()
inst.fmu.setReal(inst.vr(["f_x1"]), [12.5])
assert inst.get(["f_x1"]) == [12.5]
for k in range(3):
    inst.fmu.doStep(k * 2.5e-4, 2.5e-4)
assert inst.value("native_steps") == 0          # no native steps either
inst.close()
print("ok")
"""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_two_first_builds_at_once(fmu_dir, tmp_path):
    """Two processes building into the same empty folder at once (two first runs): the
    lock serialises them, each FMU has one linux64 binary, the project's, and the FMUs
    run. Installing the binary twice changes nothing."""
    import subprocess
    import sys

    from cosim.fmu.gateway import compile_gateway, install_gateway
    out = tmp_path / "fmus"
    code = ("import sys; from cosim.fmu.build import build_all; "
            f"build_all({str(out)!r}, {str(fmu_dir / 'gains.json')!r}, only_missing=True)")
    procs = [subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    for p in procs:
        assert p.wait(timeout=600) == 0, p.stderr.read()[-2000:]
    for name in ("AvisPlant", "GroundVibration", "NoninteractingController", "ItsController"):
        entries = zipfile.ZipFile(out / f"{name}.fmu").namelist()
        assert entries.count(f"binaries/linux64/{name}.so") == 1
        assert not [e for e in entries if e.endswith("_pythonfmu.so")]
        with zipfile.ZipFile(out / f"{name}.fmu") as z:
            assert b"PySlaveInstance" not in z.read(f"binaries/linux64/{name}.so")
            shipped = z.read(f"binaries/linux64/{name}.so")
        assert shipped == compile_gateway().read_bytes(), \
            f"{name}: the build's binary differs from this process's compile of the same sources"
        before = (out / f"{name}.fmu").read_bytes()
        assert install_gateway(out / f"{name}.fmu", name)
        assert (out / f"{name}.fmu").read_bytes() == before
    assert not list(out.glob(".build-*"))
    with _open(out, "AvisPlant") as p:
        p.fmu.doStep(0.0, CONTROLLER_STEP)


def test_memory_is_flat_over_a_thousand_instances(fmu_dir):
    """Instantiate, step and free: after 500 warm-up cycles, 1000 more grow resident
    memory by less than 256 kB (0.25 kB per instance; pythonfmu's binary leaked about
    1.2 kB, and 48 kB before the slave fixes; this one measures about 0.14 kB, the
    allocator's arenas) and sys.path not at all."""
    import subprocess
    import sys
    code = f"""
import gc, sys
from cosim.run.fmi import FmuInstance, fmi2Error
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS"):
            return int(line.split()[1])
def cycle():
    inst = FmuInstance({str(fmu_dir / "AvisPlant.fmu")!r}, "x").initialize()
    inst.fmu.doStep(0.0, 2.5e-4)
    inst.close()
for _ in range(500):
    cycle()
gc.collect()
r0, n0 = rss(), len(sys.path)
for _ in range(1000):
    cycle()
gc.collect()
print(rss() - r0, len(sys.path) - n0)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    grown_kb, path_entries = map(int, r.stdout.split())
    assert path_entries == 0
    assert grown_kb < 256, grown_kb


def test_zig_compiles_wait_for_each_other(tmp_path):
    """Two zig compiles at once can race in zig's shared cache, and the loser would fall
    back to the system compiler (other bytes, this machine's glibc): a compile waits
    while another holds the per-user lock, then gives the same bytes, from another
    folder and with a zig cache of its own (the symbol table, which named both, is
    stripped)."""
    import fcntl
    import os
    import subprocess
    import sys
    import time

    from cosim.fmu import gateway
    if not any(portable for _, portable in gateway.c_compilers()):
        pytest.skip("no zig here (the ziglang package)")
    ours = gateway.compile_gateway().read_bytes()
    got = tmp_path / "got.so"
    code = ("from pathlib import Path; from cosim.fmu import gateway; "
            f"Path({str(got)!r}).write_bytes(gateway.compile_gateway().read_bytes())")
    env = {**os.environ, "TMPDIR": str(tmp_path), "ZIG_GLOBAL_CACHE_DIR": str(tmp_path / "zig")}
    lock = tmp_path / f"avis-cosim-zig-{os.getuid()}.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)
    inode = os.fstat(fd).st_ino
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=tmp_path,
                                stderr=subprocess.PIPE)
        # the compile must come to wait on the lock (a blocked waiter in /proc/locks,
        # "->"), not finish past it
        waiting = False
        while not waiting and proc.poll() is None:
            time.sleep(0.05)
            waiting = any("->" in line and f":{inode} " in line
                          for line in open("/proc/locks").read().splitlines())
        assert waiting, "the compile ran without waiting for the lock"
    finally:
        os.close(fd)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()[-2000:]
    assert got.read_bytes() == ours and b"system compiler" not in err
