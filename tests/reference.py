"""Independent references shared by the tests (not part of the package)."""

import numpy as np
from scipy.integrate import solve_ivp


def ode_step(model, q, dq, qb, vb, f, h):
    """Integrate M ddq = -K (q - q_b) - D (dq - dq_b) + Ba f over one step, q_b ramped.

    DOP853 at rtol 1e-13: agreement with an exact map to about 1e-10 of the signal.
    """
    M, K, D, Ba = (np.array(x) for x in (model.M, model.K, model.D, model.Ba))
    Minv = np.linalg.inv(M)

    def rhs(t, s):
        qb_t = qb + vb * t
        return np.concatenate([s[6:], Minv @ (-K @ (s[:6] - qb_t) - D @ (s[6:] - vb)
                                              + Ba @ f)])

    sol = solve_ivp(rhs, (0.0, h), np.concatenate([q, dq]), method="DOP853",
                    rtol=1e-13, atol=1e-16)
    return sol.y[:6, -1], sol.y[6:, -1]
