"""The FMUs in a C host with no environment: load, step, FMU state, bad state bytes, exit.

``tests/host/fmi2_host.c`` is compiled with the system C compiler; each run gets an
empty environment (no LD_PRELOAD, PYTHONHOME, PYTHONPATH or PATH), as a C or C++
simulator started by a user would, and must exit 0.
"""

import json
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

HOST_SRC = Path(__file__).parent / "host" / "fmi2_host.c"
FMUS = ["AvisPlant", "GroundVibration", "NoninteractingController", "ItsController"]
RUNS = 10


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    out = tmp_path_factory.mktemp("host") / "fmi2_host"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-O1", "-Wall", "-Werror", f"-I{include}", "-o", str(out),
                    str(HOST_SRC), "-ldl", "-lpthread"], check=True)
    return out


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory):
    """``{identifier: (folder, guid, output value references)}``."""
    out = {}
    for name in FMUS:
        d = tmp_path_factory.mktemp(name)
        zipfile.ZipFile(fmu_dir / f"{name}.fmu").extractall(d)
        root = ET.parse(d / "modelDescription.xml").getroot()
        vrs = [sv.get("valueReference") for sv in root.find("ModelVariables")
               if sv.get("causality") == "output"]
        out[name] = (d, root.get("guid"), ",".join(vrs))
    return out


def _run(args, env=None, timeout=120):
    return subprocess.run([str(a) for a in args], env={} if env is None else env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("name", FMUS)
def test_c_host_with_no_environment(host, unzipped, tmp_path, name):
    """Load, step, save and restore the state (get/set and serialise/deserialise, both
    continuing bit-identically), refuse random bytes as a state with fmi2Error and go
    on, free, unload and exit 0: 10 runs of 20 steps, with an empty environment."""
    d, guid, vrs = unzipped[name]
    bad = tmp_path / "random.bin"
    bad.write_bytes(os.urandom(4000))
    for i in range(RUNS):
        r = _run([host, d, name, guid, 20, 2.5e-4, vrs, bad])
        assert r.returncode == 0, (i, r.returncode, r.stderr[-2000:])
        assert r.stdout.startswith(f"ok {name}")
        assert "setFMUstate: state refused: not an FMU state of this project" in r.stderr


def test_c_host_two_fmus_two_instances_each(host, unzipped):
    """Two FMUs in one process, two instances of each: 10 runs, each exits 0."""
    (d1, g1, _), (d2, g2, _) = unzipped["AvisPlant"], unzipped["NoninteractingController"]
    for i in range(RUNS):
        r = _run([host, "--two", d1, "AvisPlant", g1, d2, "NoninteractingController", g2,
                  20, 2.5e-4])
        assert r.returncode == 0, (i, r.returncode, r.stderr[-2000:])
        assert r.stdout.strip() == "ok two FMUs, four instances"


def test_c_host_instantiates_three_fmus_at_once(host, unzipped):
    """One thread per FMU, all instantiating together: one Python for the process, started
    once (each FMU's gateway has statics of its own; a lock on a file named after the
    process makes them agree)."""
    args = []
    for name in ("AvisPlant", "GroundVibration", "NoninteractingController"):
        d, guid, _ = unzipped[name]
        args += [d, name, guid]
    for i in range(10):
        r = _run([host, "--parallel", *args])
        assert r.returncode == 0, (i, r.returncode, r.stderr[-2000:])
        assert r.stdout.strip() == "ok 3 FMUs in parallel"


@pytest.mark.parametrize("form", ["file:{d}/resources", "file://localhost{d}/resources",
                                  "file://{q}/resources"])
def test_instantiate_accepts_every_file_uri_form(host, unzipped, tmp_path, form):
    """file:/..., file://localhost/... and percent-encoded names (fmpy encodes '+' and
    spaces) all reach the same folder; pythonfmu gets it in the one form it reads."""
    from urllib.parse import quote
    d = tmp_path / "c++ dir"
    shutil.copytree(unzipped["AvisPlant"][0], d)
    r = _run([host, "--instantiate", d, "AvisPlant", unzipped["AvisPlant"][1], 1,
              form.format(d=d, q=quote(str(d)))])
    assert r.returncode == 1 and r.stdout.strip() == "instantiated", r.stderr[-2000:]


def _instantiate(host, unzipped, guid=None, fmu_type=1, uri=None, env=None):
    d, own, _ = unzipped["AvisPlant"]
    uri = f"file://{d}/resources" if uri is None else uri
    return _run([host, "--instantiate", d, "AvisPlant", own if guid is None else guid,
                 fmu_type, uri], env=env)


def test_instantiate_accepts_the_right_arguments(host, unzipped):
    r = _instantiate(host, unzipped)
    assert r.returncode == 1 and r.stdout.strip() == "instantiated", r.stderr[-2000:]


@pytest.mark.parametrize("kwargs, message", [
    ({"guid": "00000000-0000-0000-0000-000000000000"},
     r"GUID '00000000-0000-0000-0000-000000000000' does not match this FMU's GUID"),
    ({"fmu_type": 0}, r"fmuType 0 is not fmi2CoSimulation \(1\)"),
    ({"uri": ""}, r"fmuResourceLocation '' is not a file: URI of an existing folder"),
    ({"uri": "file:///nonexistent/resources"},
     r"fmuResourceLocation 'file:///nonexistent/resources' is not a file: URI"),
    ({"uri": "UNZIP"}, r"is not this FMU's resources folder \(it has no slavemodule.txt\)"),
])
def test_instantiate_refuses_bad_arguments(host, unzipped, kwargs, message):
    """NULL and one logged message, never a crash."""
    import re
    if kwargs.get("uri") == "UNZIP":
        kwargs = {"uri": f"file://{unzipped['AvisPlant'][0]}"}
    r = _instantiate(host, unzipped, **kwargs)
    assert r.returncode == 0 and r.stdout.strip() == "refused", (r.returncode, r.stderr)
    assert re.search(message, r.stderr), r.stderr


def test_no_usable_python_is_one_message(host, unzipped, tmp_path):
    """Without a Python that imports numpy and scipy, instantiation returns NULL and
    says what it tried and what is needed."""
    src = unzipped["AvisPlant"][0]
    d = tmp_path / "plant"
    shutil.copytree(src, d)
    (d / "resources" / "python.txt").write_text("/nonexistent/bin/python3\n")
    empty = tmp_path / "bin"
    empty.mkdir()
    r = _run([host, "--instantiate", d, "AvisPlant", unzipped["AvisPlant"][1], 1,
              f"file://{d}/resources"],
             env={"PATH": str(empty), "AVIS_FMU_PYTHON": "/also/nonexistent/python3"})
    assert r.returncode == 0 and r.stdout.strip() == "refused", r.stderr
    log = r.stderr
    assert "found no Python 3 that imports numpy and scipy" in log
    assert "$AVIS_FMU_PYTHON /also/nonexistent/python3 (not found)" in log
    assert "the Python the FMU was built with /nonexistent/bin/python3 (not found)" in log
    assert "python3 on PATH (not found)" in log
    assert "Set AVIS_FMU_PYTHON" in log


def test_override_names_the_python(host, unzipped, tmp_path):
    """$AVIS_FMU_PYTHON comes first: the recorded Python is not needed."""
    import sys
    src = unzipped["AvisPlant"][0]
    d = tmp_path / "plant"
    shutil.copytree(src, d)
    (d / "resources" / "python.txt").write_text("/nonexistent/bin/python3\n")
    r = _run([host, "--instantiate", d, "AvisPlant", unzipped["AvisPlant"][1], 1,
              f"file://{d}/resources"], env={"AVIS_FMU_PYTHON": sys.executable})
    assert r.returncode == 1 and r.stdout.strip() == "instantiated", r.stderr[-2000:]


@pytest.mark.skipif(shutil.which("objdump") is None, reason="needs objdump (binutils)")
@pytest.mark.parametrize("name", FMUS)
def test_linux64_binary_runs_on_glibc_2_17(unzipped, name):
    """The manylinux2014 baseline: no GLIBC_ symbol version above 2.17, no libpython
    needed at link time, and pythonfmu's C++ library not shipped."""
    from cosim.fmu.gateway import GLIBC_TARGET, glibc_versions
    folder = unzipped[name][0] / "binaries" / "linux64"
    binaries = sorted(folder.iterdir())
    assert [b.name for b in binaries] == [f"{name}.so"]
    versions = glibc_versions(binaries[0])
    assert versions and max(versions) <= GLIBC_TARGET, versions
    needed = subprocess.run(["objdump", "-p", str(binaries[0])], capture_output=True,
                            text=True, check=True).stdout
    libs = sorted(line.split()[1] for line in needed.splitlines()
                  if line.strip().startswith("NEEDED"))
    assert not [lib for lib in libs if "python" in lib or "stdc++" in lib], libs


@pytest.mark.parametrize("name", FMUS)
def test_c_host_careless_calls_are_refused_and_the_instance_steps_on(host, unzipped, name):
    """lastSuccessfulTime after a restore; NULL arrays, sizes and states; wrong types and
    unknown value references; a state size of 2**62 and SIZE_MAX; a garbage *FMUstate on
    entry; fmusim v0.0.39's fmi2FreeFMUstate with the state itself: each returns the
    expected status, nothing crashes, and the instance steps on after each."""
    d, guid, vrs = unzipped[name]
    r = _run([host, "--abuse", d, name, guid, vrs.split(",")[0]])
    assert r.returncode == 0, (r.returncode, r.stderr[-3000:])
    assert r.stdout.strip() == f"ok abuse {name}"
    log = r.stderr
    assert "unexpected Python exception" not in log and "Traceback" not in log, log[-3000:]
    for text in ("fmi2GetReal: the value-reference array is NULL",
                 "fmi2SetString: the value array is NULL",
                 "fmi2GetFMUstate: the FMUstate pointer is NULL",
                 "fmi2SerializedFMUstateSize: the size pointer is NULL",
                 "fmi2DeSerializeFMUstate: cannot take 4611686018427387904 bytes",
                 "fmi2GetInteger: value reference 0 is the Real variable ",
                 "fmi2SetBoolean: value reference 99999 is not a variable of this FMU",
                 "fmi2SetFMUstate: the state is not a live FMU state of this FMU"):
        assert text in log, (text, log[-3000:])


def _fake_python(tmp_path, home, path=None, name="fakepython"):
    """A "python3" whose probe reports the real libpython with another home (and, if
    given, another sys.path)."""
    import sys
    import sysconfig
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    if path is None:
        path = subprocess.run([sys.executable, "-E", "-c", "import os, sys; print(os.pathsep."
                               "join(p for p in sys.path if p))"], capture_output=True,
                              text=True, check=True).stdout.strip()
    fake = tmp_path / name
    fake.write_text(f"#!/bin/sh\necho lib={lib}\necho home={home}\necho path={path}\n")
    fake.chmod(0o755)
    return fake


def test_a_python_with_a_bogus_home_is_skipped_for_the_next(host, unzipped, tmp_path):
    """$AVIS_FMU_PYTHON names a Python whose probe reports a prefix without a standard
    library: it is skipped with a message and the recorded Python runs the FMU (with
    PYTHONHOME set around Py_InitializeEx, the host died in Py_FatalError before)."""
    fake = _fake_python(tmp_path, "/nonexistent/prefix")
    r = _instantiate(host, unzipped, env={"AVIS_FMU_PYTHON": str(fake)})
    assert r.returncode == 1 and r.stdout.strip() == "instantiated", (r.returncode,
                                                                      r.stderr[-2000:])
    assert re.search(rf"skipped \$AVIS_FMU_PYTHON {re.escape(str(fake))} \(its home "
                     r"/nonexistent/prefix has no standard library", r.stderr), r.stderr
    d, guid, vrs = unzipped["AvisPlant"]
    r = _run([host, d, "AvisPlant", guid, 20, 2.5e-4, vrs], env={"AVIS_FMU_PYTHON": str(fake)})
    assert r.returncode == 0 and r.stdout.startswith("ok AvisPlant"), r.stderr[-2000:]


def test_a_python_that_fails_to_initialise_never_aborts_the_host(host, unzipped, tmp_path):
    """A home that passes the landmark check (an os.py) but cannot start Python: the
    initialisation reports its error, nothing aborts, and since the same libpython cannot
    be initialised twice in a process, instantiation returns NULL with one message that
    says so for each candidate."""
    import sys
    home = tmp_path / "home"
    stdlib = home / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    stdlib.mkdir(parents=True)
    (stdlib / "os.py").write_text("")
    fake = _fake_python(tmp_path, home, path=str(home / "nothing"))
    r = _instantiate(host, unzipped, env={"AVIS_FMU_PYTHON": str(fake)})
    assert r.returncode == 0 and r.stdout.strip() == "refused", (r.returncode,
                                                                 r.stderr[-2000:])
    assert "Python initialisation failed" in r.stderr, r.stderr[-2000:]
    assert "cannot be initialised a second time in this process" in r.stderr, r.stderr


def _baked_edit(change):
    def edit(data):
        baked = json.loads(data)
        change(baked)
        return json.dumps(baked).encode()
    return edit


@pytest.mark.parametrize("name, edit, match", [
    ("AvisPlant", lambda b: b"{not json", r"resources/baked\.json is not valid JSON"),
    ("AvisPlant", _baked_edit(lambda b: b["params"].update(m=-1)),
     r"resources/baked\.json: .*'m' must be positive, got -1"),
    ("NoninteractingController", _baked_edit(lambda b: b.update(max_step=-1)),
     r"resources/baked\.json: max_step = -1\.0 is out of range; expected >= 0"),
    ("ItsController", _baked_edit(lambda b: b.update(F=b["F"][:5])),
     r"resources/baked\.json: F must have shape \(6, 12\), got \(5, 12\)"),
], ids=["invalid JSON", "m = -1", "max_step = -1", "F of 5 rows"])
def test_a_bad_baked_file_makes_instantiate_return_null(host, unzipped, tmp_path, name, edit,
                                                       match):
    """NULL from fmi2Instantiate, one message naming the file and the value, and no
    claim that an instance exists (it said "refuses further calls until fmi2Reset")."""
    src, guid, _ = unzipped[name]
    d = tmp_path / name
    shutil.copytree(src, d)
    baked = d / "resources" / "baked.json"
    baked.write_bytes(edit(baked.read_bytes()))
    r = _run([host, "--instantiate", d, name, guid, 1, f"file://{d}/resources"])
    assert r.returncode == 0 and r.stdout.strip() == "refused", (r.returncode, r.stderr)
    assert re.search(match, r.stderr), r.stderr
    assert "fmi2Reset" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert "no instance was created" in r.stderr, r.stderr
