"""Command line and gains.json: schema, and an independent re-check from the file alone."""

import json
import subprocess
import sys

import control
import numpy as np
import pytest
from scipy.linalg import expm

from cosim import AvisModel, AvisParameters, GainSet, load_gains
from cosim.cli import build_parser, main
from cosim.core.parameters import CONTROLLER_STEP
from cosim.design.defaults import EFFORT_CORNER_HZ, EFFORT_WEIGHT

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def design_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    proc = subprocess.run([sys.executable, "-m", "cosim", "design", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


def test_gains_json_schema(design_dir):
    data = json.loads((design_dir / "gains.json").read_text())
    assert list(data) == ["noninteracting", "its", "paper-noninteracting", "paper-its"]
    for name, e in data.items():
        assert np.array(e["F"]).shape == (6, 12)
        assert np.array(e["G"]).shape == (6, 6)
        assert np.array(e["Kff"]).shape == (6, 12)
        assert np.array(e["poles"]).shape == (18, 2)
        assert isinstance(e["hinf"], float)
        if name == "its":                 # the LMI design; the others have no LMI bound
            assert isinstance(e["gamma_bound"], float)
        else:
            assert e["gamma_bound"] is None
        assert AvisParameters.from_dict(e["model"]) == AvisParameters()
    assert np.any(np.array(data["noninteracting"]["Kff"]) != 0)
    for name in ("its", "paper-noninteracting", "paper-its"):
        assert not np.any(np.array(data[name]["Kff"]))
    report = (design_dir / "design.md").read_text()
    assert "Design time" in report and " s**" in report


def test_independent_recheck_from_json(design_dir):
    """Rebuild the closed loops from gains.json and its model only, with own algebra."""
    data = json.loads((design_dir / "gains.json").read_text())
    for name, e in data.items():
        p = AvisParameters.from_dict(e["model"])
        m = AvisModel(p)
        F, G, Kff = (np.array(e[k]) for k in ("F", "G", "Kff"))
        Mi = np.linalg.inv(np.array(m.M))
        A = np.block([[np.zeros((6, 6)), np.eye(6)], [-Mi @ m.K, -Mi @ m.D]])
        B = np.vstack([np.zeros((6, 6)), Mi])
        C = np.hstack([np.eye(6), np.zeros((6, 6))])
        Acl = np.block([[A - B @ F, B @ G], [-C, np.zeros((6, 6))]])
        poles = np.linalg.eigvals(Acl)
        assert poles.real.max() < 0, name
        np.testing.assert_allclose(np.sort_complex(poles),
                                   np.sort_complex([complex(*x) for x in e["poles"]]),
                                   rtol=1e-8)
        # gamma: z = [Y; rho W(s) diag(K)^-1 U], W = s / (s + a), from the ground
        # w = [e; de / (K_ii/D_ii)] through K and D, with W and the stacking done by
        # python-control
        rho, a = EFFORT_WEIGHT, 2 * np.pi * EFFORT_CORNER_HZ
        Kd = np.diag(np.diag(m.K))
        corner = np.diag(np.diag(m.K) / np.diag(m.D))
        Bw = np.vstack([np.zeros((6, 12)), np.hstack([Mi @ m.K, Mi @ m.D @ corner]),
                        np.zeros((6, 12))])
        Cy18 = np.hstack([C, np.zeros((6, 6))])
        effort = control.ss(Acl, Bw, np.linalg.inv(Kd) @ np.hstack([-F, G]), 0)
        W = control.ss(-a * np.eye(6), np.eye(6), -rho * a * np.eye(6), rho * np.eye(6))
        pose = control.ss(Acl, Bw, Cy18, 0)
        split = control.ss([], [], [], np.vstack([np.eye(12), np.eye(12)]))  # same w to both
        Z = control.series(split, control.append(pose, control.series(effort, W)))
        hinf = control.norm(Z, p="inf", tol=1e-10)
        assert hinf == pytest.approx(e["hinf"], rel=1e-6)
        if e["gamma_bound"] is not None:
            assert hinf <= e["gamma_bound"] <= 1.01 * hinf
        # the sampled loop as co-simulated: step h, one step of computation delay,
        # state [X; v; U_prev]
        h = e["controller_step"]
        assert e["controller_delay_steps"] == 1
        S = np.zeros((18, 18))
        S[:12, :12], S[:12, 12:] = A, B
        E = expm(S * h)
        Md = np.block([[E[:12, :12], np.zeros((12, 6)), E[:12, 12:]],
                       [-h * C, np.eye(6), np.zeros((6, 6))],
                       [-F, G, np.zeros((6, 6))]])
        radius = np.abs(np.linalg.eigvals(Md)).max()
        assert radius < 1
        assert radius == pytest.approx(e["sampled_spectral_radius"], rel=1e-9)
        # decoupling r -> Y and ground -> Y (with dq_b = s q_b), rotations in metres at
        # the radius of gyration
        w = 2j * np.pi * np.logspace(-2, 3, 300)
        arm = np.sqrt(np.diag(m.M) / p.m)
        norm = arm[:, None] / arm[None, :]
        Bq = np.vstack([np.zeros((6, 6)), Mi @ m.K + Mi @ Kff[:, :6], np.zeros((6, 6))])
        Bv = np.vstack([np.zeros((6, 6)), Mi @ m.D + Mi @ Kff[:, 6:], np.zeros((6, 6))])
        Br = np.vstack([np.zeros((12, 6)), np.eye(6)])
        Cy = np.hstack([C, np.zeros((6, 6))])
        worst_r = worst_g = 0.0
        for wk in w:
            X = np.linalg.solve(wk * np.eye(18) - Acl, np.hstack([Br, Bq + wk * Bv]))
            for H, key in ((np.abs(Cy @ X[:, :6]) * norm, "r"),
                           (np.abs(Cy @ X[:, 6:]) * norm, "g")):
                off = (H - np.diag(np.diag(H))).max(axis=0) / np.diag(H)
                if key == "r":
                    worst_r = max(worst_r, off.max())
                else:
                    worst_g = max(worst_g, off.max())
        assert worst_r <= e["decoupling_r_to_Y"] * (1 + 1e-6) + 1e-12
        if name == "noninteracting":
            assert worst_r < 1e-9 and worst_g < 1e-9
        if name == "paper-its":
            assert worst_r > 0.1


def test_load_gains_roundtrip(design_dir):
    sets = load_gains(design_dir / "gains.json")
    assert isinstance(sets["its"], GainSet)
    assert sets["noninteracting"].feedforward and not sets["its"].feedforward


def test_figures_from_gains(design_dir, tmp_path):
    assert main(["figures", "--out", str(tmp_path), "--gains",
                 str(design_dir / "gains.json")]) == 0
    for name in ("fig3_transmissibility.png", "fig5_positioning.png",
                 "fig4_ground_steps_continuous.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000


def test_help_explains_every_option(capsys):
    """Every option of every command appears in its --help with a help text."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for cmd, p in sub.choices.items():
        for action in p._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{cmd} {action.option_strings} has no help text"
        with pytest.raises(SystemExit):
            parser.parse_args([cmd, "--help"])
        text = capsys.readouterr().out
        for action in p._actions:
            for opt in action.option_strings:
                assert opt in text, (cmd, opt)
    for cmd in ("design", "figures", "demo"):
        with pytest.raises(SystemExit):
            parser.parse_args([cmd, "--help"])
        text = capsys.readouterr().out
        for opt in ("--out",):
            assert opt in text
        if cmd != "figures":
            for opt in ("--alpha", "--omega-max", "--zeta-min", "--effort-weight",
                        "--effort-corner", "--controller-step"):
                assert opt in text


def test_bad_gains_file_clear_error(tmp_path, capsys):
    bad = tmp_path / "gains.json"
    bad.write_text("[1, 2]")
    assert main(["figures", "--out", str(tmp_path), "--gains", str(bad)]) == 2
    assert "must hold a JSON object keyed by gain-set name" in capsys.readouterr().err


def test_build_fmus_script(design_dir, tmp_path):
    """``python build_fmus.py --out DIR --gains FILE`` writes four validated FMUs."""
    from fmpy.validation import validate_fmu

    proc = subprocess.run([sys.executable, "build_fmus.py", "--out", str(tmp_path),
                           "--gains", str(design_dir / "gains.json")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    for name in ("AvisPlant", "GroundVibration", "NoninteractingController", "ItsController"):
        assert validate_fmu(str(tmp_path / f"{name}.fmu")) == []
    helptext = subprocess.run([sys.executable, "build_fmus.py", "--help"], capture_output=True,
                              text=True).stdout
    for opt in ("--out", "--gains", "--no-gateway"):
        assert opt in helptext


def test_simulate_paper_steps_csv_matches_independent_loop(fmu_dir, tmp_path):
    """Acceptance of the master issue: the CSV's pose columns against a sampled-data loop
    written here with python-control's ZOH discretisation (ideal steps: the ground is
    constant within a step, and each jump adds the damper impulse M^-1 D Δq_b to dq).
    The plant's outputs are its state before a jump at t_k, and the controller's force
    over [t_k, t_k+1) is the one it computed from the outputs of t_k-1."""
    out = tmp_path / "r.csv"
    assert main(["simulate", "paper-steps", "--controller", "noninteracting",
                 "--stop", "7", "--out", str(out), "--fmus", str(fmu_dir)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    arr = np.loadtxt(out, delimiter=",", skiprows=1)
    data = {name: arr[:, i] for i, name in enumerate(header)}
    g = load_gains(fmu_dir / "gains.json")["noninteracting"]
    m = AvisModel()
    h = CONTROLLER_STEP
    n, n1 = round(7 / h), round(1 / h)
    Bin = np.hstack([m.B, m.Bg[:, :6]])              # inputs [U; q_b], dq_b = 0 in a step
    sysd = control.c2d(control.ss(m.A, Bin, np.eye(12), 0), h, method="zoh")
    Phi, Gam = sysd.A, sysd.B
    Lw = np.linalg.solve(m.M, m.D)
    X, v, qb_prev, U_held = np.zeros(12), np.zeros(6), np.zeros(6), np.zeros(6)
    poses = np.empty((n + 1, 6))
    for k in range(n + 1):
        qb = np.zeros(6)
        for i in range(6):
            qb[i] = 0.01 if k >= (i + 1) * n1 else 0.0
        poses[k] = X[:6]
        U_next = -g.F @ X + g.G @ v + g.Kff @ np.concatenate([qb, np.zeros(6)])
        X[6:] += Lw @ (qb - qb_prev)
        qb_prev = qb
        X = Phi @ X + Gam @ np.concatenate([U_held, qb])
        v = v + h * (0.0 - poses[k])
        U_held = U_next
    got = np.column_stack([data[f"plant.{a}"] for a in
                           ("x", "y", "z", "phi_x", "phi_y", "phi_z")])
    np.testing.assert_array_equal(data["time"], np.arange(n + 1) * h)
    np.testing.assert_allclose(got, poses, rtol=0, atol=1e-10 * np.abs(poses).max())


def test_simulate_delay_and_divergence(fmu_dir, tmp_path, capsys):
    """--delay within the certified margin stays bounded; far beyond it the run diverges:
    exit code 1, a message naming the variable and the time, the rows up to there kept."""
    margin = load_gains(fmu_dir / "gains.json")["noninteracting"].certificate[
        "delay_margin_steps"]
    out = tmp_path / "ok.csv"
    assert main(["simulate", "paper-steps", "--stop", "2", "--delay", str(margin),
                 "--algorithm", "jacobi", "--out", str(out), "--fmus", str(fmu_dir)]) == 0
    bad = tmp_path / "bad.csv"
    code = main(["simulate", "paper-steps", "--stop", "3", "--delay", "12",
                 "--out", str(bad), "--fmus", str(fmu_dir)])
    err = capsys.readouterr().err
    assert code == 1
    assert "error: the run diverged: plant." in err and "with --delay 12" in err
    assert not bad.exists()                     # the rows up to it: beside, marked partial
    bad = tmp_path / "bad.partial.csv"
    rows = np.loadtxt(bad, delimiter=",", skiprows=1)
    assert 1 < len(rows) < round(3 / CONTROLLER_STEP) + 1
    pose = rows[:, [header_index(bad, f"plant.{a}") for a in ("x", "y", "z")]]
    assert np.abs(pose[:-1]).max() <= 1.0 < np.abs(rows[-1, 1:]).max()


def header_index(path, name):
    return path.read_text().splitlines()[0].split(",").index(name)
