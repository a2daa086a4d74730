"""A co-located PD controller written apart from the project: plain pythonfmu.

Each actuator pushes against its own sensor: f_i = -kp d_i - kd s_i. Sixteen
sensor inputs, eight force outputs, no ground or reference inputs, and names of
its own when built with ``RENAMED`` (positions in mm, forces in kN).
"""

import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

AXES = ("x1", "x2", "y1", "y2", "z1", "z2", "z3", "z4")
RENAMED = False          # the build rewrites this line for the renamed variant
NAN_FROM = -1.0          # >= 0: the first force output is NaN from then on [s] (a bug)
SLEEP_S = 0.0            # > 0: each step sleeps this long [s] (too slow for real time)
KP, KD = 5.0e4, 3.0e3    # N/m, N s/m per actuator


class ColocatedPD(Fmi2Slave):
    author = "a colleague"
    description = "co-located PD per actuator"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.kp, self.kd = KP, KD
        self.register_variable(Real("kp", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("kd", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        for a in AXES:
            d, s, f = (f"pos_{a}_mm", f"vel_{a}_mm_s", f"F_{a}_kN") if RENAMED else \
                (f"d_{a}", f"s_{a}", f"f_{a}")
            setattr(self, d, 0.0)
            setattr(self, s, 0.0)
            setattr(self, f, 0.0)
            self.register_variable(Real(d, causality=Fmi2Causality.input))
            self.register_variable(Real(s, causality=Fmi2Causality.input))
            self.register_variable(Real(f, causality=Fmi2Causality.output))
        self._names = [((f"pos_{a}_mm", f"vel_{a}_mm_s", f"F_{a}_kN") if RENAMED
                        else (f"d_{a}", f"s_{a}", f"f_{a}")) for a in AXES]

    def do_step(self, current_time, step_size):
        # computed from the inputs at the start of the step, read at its end: one step
        # of computation delay and no direct feedthrough, like a digital controller
        k = 1e-3 if RENAMED else 1.0          # mm -> m, and N -> kN
        for d, s, f in self._names:
            force = -self.kp * getattr(self, d) * k - self.kd * getattr(self, s) * k
            setattr(self, f, force * k)
        if 0.0 <= NAN_FROM <= current_time + step_size + 1e-12:
            setattr(self, self._names[0][2], float("nan"))
        if SLEEP_S > 0.0:
            time.sleep(SLEEP_S)
        return True
