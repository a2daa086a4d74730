"""The master's handling of the system: failures, feedthrough and order, connections, sessions."""

import numpy as np
import pytest

from cosim.core.parameters import CONTROLLER_STEP
from cosim.run.master import Master, MasterError, simulate
from cosim.run.scenarios import scenario
from cosim.run.system import InputEvent, SystemSpec

from .reference import rewrite_fmu

pytestmark = [pytest.mark.integration, pytest.mark.slow]
POSE = ["x", "y", "z", "phi_x", "phi_y", "phi_z"]
H = CONTROLLER_STEP


def _pose(res, inst="plant"):
    return np.column_stack([res[f"{inst}.{n}"] for n in POSE])


def test_failure_names_where_and_keeps_results(fmu_dir):
    spec = scenario("paper-steps", fmu_dir, "noninteracting", step=1e-3 / 2, stop=1.0)
    spec.events.append(InputEvent(0.5, "controller.r_x", float("nan")))
    with pytest.raises(MasterError) as exc:
        simulate(spec)
    e = exc.value
    assert e.instance == "controller" and e.function == "fmi2SetReal" and e.status == 3
    assert e.step == 1000 and e.time == 0.5
    assert "r_x = nan is not finite" in str(e)
    assert len(e.result.data) == 1000 and e.result.time[-1] == 999 * 5e-4


def _with_feedthrough(*inputs):
    """Edit for a modelDescription: every output declared to depend on ``inputs``, as a
    foreign FMU with direct feedthrough would declare it."""
    def edit(xml: bytes) -> bytes:
        import xml.etree.ElementTree as ET
        root = ET.fromstring(xml)
        index = {sv.get("name"): i + 1 for i, sv in enumerate(root.find("ModelVariables"))}
        for u in root.find("ModelStructure/Outputs"):
            u.set("dependencies", " ".join(str(index[f]) for f in inputs))
        return ET.tostring(root)
    return edit


def _fmus_with_feedthrough(fmu_dir, out, **edits):
    for name in ("GroundVibration", "AvisPlant", "NoninteractingController"):
        if name in edits:
            rewrite_fmu(fmu_dir / f"{name}.fmu", out / f"{name}.fmu", "modelDescription.xml",
                        _with_feedthrough(*edits[name]))
        else:
            (out / f"{name}.fmu").write_bytes((fmu_dir / f"{name}.fmu").read_bytes())
    return out


def test_algebraic_loop_refused(fmu_dir, tmp_path):
    """Our FMUs have no feedthrough; a plant and a controller that both declared some
    would close an algebraic loop."""
    d = _fmus_with_feedthrough(fmu_dir, tmp_path, AvisPlant=("f_x1",),
                               NoninteractingController=("d_x1",))
    with pytest.raises(MasterError, match=r"algebraic loop through instances \['plant', "
                                          r"'controller'\]"):
        Master(scenario("paper-steps", d, "noninteracting"))


def test_order_from_dependencies(fmu_dir, tmp_path):
    """Gauss-Seidel reads a feedthrough FMU's outputs after its sources, whatever the
    listing; with no feedthrough (our FMUs) any order computes the same."""
    d = _fmus_with_feedthrough(fmu_dir, tmp_path, AvisPlant=("x_b",))
    spec = scenario("paper-steps", d, "noninteracting")
    spec.instances.reverse()
    order = Master(spec).order
    assert order.index("ground") < order.index("plant")
    spec = scenario("paper-steps", fmu_dir, "noninteracting")
    spec.instances.reverse()
    assert Master(spec).order == ["controller", "plant", "ground"]


def test_ambiguous_and_bad_connections(fmu_dir):
    two = SystemSpec([{"name": "g1", "fmu": str(fmu_dir / "GroundVibration.fmu")},
                      {"name": "g2", "fmu": str(fmu_dir / "GroundVibration.fmu")},
                      {"name": "plant", "fmu": str(fmu_dir / "AvisPlant.fmu")}], stop=0.01,
                     step=1e-3)
    with pytest.raises(MasterError, match=r"input 'plant.x_b' matches outputs of \['g1', 'g2'\]"):
        Master(two)
    two.connections = {f"plant.{n}": f"g1.{n}" for n in
                       ["x_b", "y_b", "z_b", "phi_xb", "phi_yb", "phi_zb", "v_xb", "v_yb",
                        "v_zb", "omega_xb", "omega_yb", "omega_zb"]}
    assert len(simulate(two).data) == 11
    two.connections["plant.nope"] = "g1.x_b"
    with pytest.raises(MasterError, match=r"no Real input 'nope' in instance 'plant'"):
        Master(two)


def test_record_subset_interval_and_csv(fmu_dir, tmp_path):
    spec = scenario("paper-steps", fmu_dir, "its", step=5e-4, stop=1.5,
                    record=["plant.x", "controller.f_x1"], output_interval=0.01)
    res = simulate(spec)
    assert res.columns == ["time", "plant.x", "controller.f_x1"]
    # recorded every 20th point of the integer grid t_k = 0 + k*h
    np.testing.assert_array_equal(res.time, 0.0 + np.arange(0, 3001, 20) * 5e-4)
    path = res.to_csv(tmp_path / "r.csv")
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back[:, 1], res["plant.x"])     # %.17g round-trips
    assert path.read_text().splitlines()[0] == "time,plant.x,controller.f_x1"


def test_session_reuses_instances_with_identical_results(fmu_dir):
    """Reset and reuse (batch runs) gives the same numbers as fresh instances."""
    from cosim.run.master import Session
    a = scenario("paper-steps", fmu_dir, "noninteracting", stop=1.2, plant_start={"m": 320.0})
    b = scenario("paper-steps", fmu_dir, "noninteracting", stop=1.2)
    fresh = [_pose(simulate(s)) for s in (a, b, a)]
    with Session() as sess:
        reused = [_pose(simulate(s, session=sess)) for s in (a, b, a)]
        assert len(sess.instances) == 3
    for f, r in zip(fresh, reused, strict=True):
        np.testing.assert_array_equal(f, r)
    assert not np.array_equal(fresh[0], fresh[1])


def test_a_run_leaves_nothing_in_the_temporary_folder(fmu_dir, tmp_path):
    """The FMUs are extracted into the per-user cache (one entry per content, kept for
    the next run), not into the temporary folder."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    code = f"""
from cosim.run.fmi import EXTRACTED
from cosim.run.master import simulate
from cosim.run.scenarios import scenario
simulate(scenario("paper-steps", {str(fmu_dir)!r}, "noninteracting", stop=0.01))
print("\\n".join(EXTRACTED))
"""
    (tmp_path / "tmp").mkdir()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "TMPDIR": str(tmp_path / "tmp")})
    assert r.returncode == 0, r.stderr[-2000:]
    dirs = r.stdout.split()
    assert len(dirs) == 3 and all(Path(d).is_dir() for d in dirs)
    assert not list((tmp_path / "tmp").iterdir())


def _ground_steps(fmu_dir, amplitude, connections=None, delays=None):
    spec = scenario("paper-steps", fmu_dir, "none", stop=1.3, rise_time=0.02,
                    record=["plant.x", "plant.phi_y", "plant.v_x"])
    spec.instances[0].start_values["step_amplitude[1]"] = amplitude
    spec.connections = dict(connections or {})
    spec.delays = dict(delays or {})
    return simulate(spec)


def test_linear_connections(fmu_dir, tmp_path):
    """A connection may be a linear combination of outputs (a unit or sign change, a
    coordinate transformation). Doubling the ground's x step through the connection
    equals doubling it in the source, bit for bit (scaling by 2 is exact), delays
    included; an identity combination equals a plain connection."""
    double = {"plant.x_b": {"ground.x_b": 2.0}, "plant.v_xb": {"ground.v_xb": 2.0}}
    a = _ground_steps(fmu_dir, 0.02)
    b = _ground_steps(fmu_dir, 0.01, double)
    assert np.abs(a["plant.x"]).max() > 1e-3
    for c in ("plant.x", "plant.phi_y", "plant.v_x"):
        np.testing.assert_array_equal(a[c], b[c])
    a = _ground_steps(fmu_dir, 0.02, delays={"plant": 3})
    b = _ground_steps(fmu_dir, 0.01, double, delays={"plant": 3})
    np.testing.assert_array_equal(a["plant.x"], b["plant.x"])
    c = _ground_steps(fmu_dir, 0.01, {"plant.x_b": {"ground.x_b": 1.0}})
    d = _ground_steps(fmu_dir, 0.01)
    np.testing.assert_array_equal(c["plant.x"], d["plant.x"])


def test_linear_connection_combines_sources():
    from cosim.run.exchange import Combined
    lin = Combined([[(0, 1.0), (2, 0.5)], [(1, -1.0)], [(2, 1.0), (2, 1.0)]])
    out = np.zeros(3)
    lin.bind(out, 0)
    vals = np.array([1.0, 2.0, 4.0])
    lin.push(vals, 0)
    np.testing.assert_array_equal(out, [3.0, -2.0, 8.0])
    late = np.zeros(3)
    lin2 = Combined([[(0, 1.0)], [(1, 1.0)], [(2, 1.0)]]).bind(late, 2)
    seen = []
    for k in range(4):
        lin2.push(vals * (k + 1), k)
        seen.append(late.copy())
    np.testing.assert_array_equal(seen[0], 0.0)          # nothing arrived yet
    np.testing.assert_array_equal(seen[2], vals)         # step 0's values, two steps late
    np.testing.assert_array_equal(seen[3], 2 * vals)


def test_linear_connection_errors_and_ssp(fmu_dir, tmp_path):
    from cosim.core.errors import ParameterError
    from cosim.run.ssp import export_ssp
    spec = scenario("paper-steps", fmu_dir, "noninteracting", stop=0.01)
    spec.connections = {"controller.d_x1": {"plant.nope": 1.0}}
    with pytest.raises(MasterError, match=r"connection 'controller.d_x1' <- 'plant.nope': "
                                          r"no Real output 'nope'"):
        Master(spec)
    spec.connections = {"controller.d_x1": {"plant.d_x1": float("inf")}}
    with pytest.raises(MasterError, match=r"gain inf is not finite"):
        Master(spec)
    spec.connections = {"controller.d_x1": {"plant.d_x1": 0.5, "plant.d_x2": 0.5}}
    with pytest.raises(ParameterError, match=r"combines 2 outputs; SSP 1.0 connections have "
                                             r"one source each"):
        export_ssp(spec, tmp_path / "s.ssp")
    # fmpy's simulate_ssp ignores SSP's linear transformations: a scale is refused
    spec.connections = {"controller.d_x1": {"plant.d_x1": -1.0}}
    with pytest.raises(ParameterError, match=r"has gain -1 .*ignores SSP's linear"):
        export_ssp(spec, tmp_path / "s.ssp")
    assert not (tmp_path / "s.ssp").exists()
