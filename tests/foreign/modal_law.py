"""A controller in modal coordinates, written apart from the project: plain pythonfmu.

It reads the pose and rate x ... omega_z, the ground pose and rate and the pose
references, and writes the generalised forces f_x ... tau_z: the integral-type
servo law U = -F X + G v + Kff [q_b; v_b], v <- v + h (r - Y), with one step of
computation delay. The gains come from modal_gains.json beside this script.
"""

import json
import os

from pythonfmu import Fmi2Causality, Fmi2Slave, Real

POSE = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
RATE = ("v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z")
GROUND = ("x_b", "y_b", "z_b", "phi_xb", "phi_yb", "phi_zb",
          "v_xb", "v_yb", "v_zb", "omega_xb", "omega_yb", "omega_zb")
REFS = ("r_x", "r_y", "r_z", "r_phi_x", "r_phi_y", "r_phi_z")
OUT = ("f_x", "f_y", "f_z", "tau_x", "tau_y", "tau_z")


class ModalLaw(Fmi2Slave):
    author = "a colleague"
    description = "integral-type servo law in the paper's coordinates"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        with open(os.path.join(self.resources, "modal_gains.json")) as fh:
            g = json.load(fh)
        self.F, self.G, self.K = g["F"], g["G"], g["Kff"]
        for n in POSE + RATE + GROUND + REFS:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input))
        for n in OUT:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.output))
        self.v = [0.0] * 6

    def do_step(self, current_time, step_size):
        X = [getattr(self, n) for n in POSE + RATE]
        B = [getattr(self, n) for n in GROUND]
        for i, n in enumerate(OUT):
            u = -sum(self.F[i][j] * X[j] for j in range(12))
            u += sum(self.G[i][j] * self.v[j] for j in range(6))
            u += sum(self.K[i][j] * B[j] for j in range(12))
            setattr(self, n, u)
        for i, r in enumerate(REFS):
            self.v[i] += step_size * (getattr(self, r) - X[i])
        return True
