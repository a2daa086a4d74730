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


def quad_step(model, x, qb, vb, f, h):
    """Variation of constants by adaptive quadrature, in (q, dq) coordinates:

    ``x+ = e^{Ah} x + int_0^h e^{A(h-s)} (Bf f + Bq (qb + vb s) + Bv vb) ds``.
    Independent of the plant's augmented-exponential algebra; quad_vec at
    1e-15 makes it agree to round-off (about 1e-13 relative).
    """
    from scipy.integrate import quad_vec
    from scipy.linalg import expm

    A = np.array(model.A)
    Bf = np.array(model.Ba_state)
    Bg = np.array(model.Bg)
    Bq, Bv = Bg[:, :6], Bg[:, 6:]

    def integrand(s):
        return expm(A * (h - s)) @ (Bf @ f + Bq @ (qb + vb * s) + Bv @ vb)

    forced, _ = quad_vec(integrand, 0.0, h, epsabs=0.0, epsrel=1e-15, limit=200)
    return expm(A * h) @ x + forced


def rewrite_fmu(src, dst, member, edit):
    """Copy the FMU ``src`` to ``dst`` with ``edit(bytes) -> bytes`` applied to ``member``.

    For tests that need a damaged or altered FMU (bad baked values, renamed variables).
    """
    import zipfile
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == member:
                data = edit(data)
            zout.writestr(item, data)
    return dst
