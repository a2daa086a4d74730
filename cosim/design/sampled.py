"""The sampled-data loop as the FMUs run it: delays, margins and the largest stable step."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from ..core.gains import GainSet
from ..core.model import AvisModel
from .defaults import CONTROLLER_DELAY

__all__ = ["CONTROLLER_DELAY", "plant_zoh", "delayed_loop_matrix", "predictor_loop_matrix",
           "spectral_radius", "delay_margin_steps", "gain_margin", "max_stable_step"]


#: Largest condition number of the plant's eigenvectors for which the step maps are
#: computed modally (error about that times the machine epsilon); above it, expm.
MODAL_COND = 1e6


@lru_cache(maxsize=16)
def _modal(A_bytes: bytes, B_bytes: bytes, n: int, m: int):
    """``(lam, V, V^-1 B, V^-1)`` of a diagonalisable, invertible ``A``; ``None`` otherwise."""
    A = np.frombuffer(A_bytes).reshape(n, n)
    B = np.frombuffer(B_bytes).reshape(n, m)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > MODAL_COND or np.min(np.abs(lam)) < 1e-9 * np.abs(A).max():
        return None
    Vi = np.linalg.inv(V)
    return lam, V, Vi @ B, Vi


@lru_cache(maxsize=1024)
def _zoh(A_bytes: bytes, B_bytes: bytes, n: int, m: int, h: float):
    """``exp(A h)`` and ``int_0^h exp(A s) ds B``: modally when ``A`` allows it (the margin
    and step scans evaluate hundreds of steps), else by the augmented exponential."""
    modal = _modal(A_bytes, B_bytes, n, m)
    if modal is not None:
        lam, V, ViB, Vi = modal
        e = np.exp(lam * h)
        Phi = ((V * e) @ Vi).real
        Gam = ((V * ((e - 1.0) / lam)) @ ViB).real
        return Phi, Gam
    A = np.frombuffer(A_bytes).reshape(n, n)
    B = np.frombuffer(B_bytes).reshape(n, m)
    S = np.zeros((n + m, n + m))
    S[:n, :n], S[:n, n:] = A, B
    E = expm(S * h)
    return E[:n, :n].copy(), E[:n, n:].copy()


def plant_zoh(model: AvisModel, h: float):
    """``(Phi, Gamma)``: exact discretisation of ``dX = A X + B U`` with ``U`` held over ``h``.

    Parameters
    ----------
    model : AvisModel
        The table.
    h : float
        Step [s].
    """
    A = np.ascontiguousarray(model.A, float)
    B = np.ascontiguousarray(model.B, float)
    return _zoh(A.tobytes(), B.tobytes(), A.shape[0], B.shape[1], float(h))


def _steps(name: str, value) -> int:
    if value < 0 or int(value) != value:
        raise ValueError(f"{name} must be a non-negative integer number of steps, "
                         f"got {value!r}")
    return int(value)


def _loop_with_buffer(model: AvisModel, h: float, n_buf: int, gain: float):
    """``(M, Phi, Gam, C)``: plant, integrator and a buffer of ``n_buf`` commands.

    State ``[X; v; U_1 .. U_n_buf]``, the newest command first; the oldest acts on
    the plant (times ``gain``) and the buffer shifts. The caller fills in how the
    newest command is computed (rows ``18:24``).
    """
    Phi, Gam = plant_zoh(model, h)
    C = np.asarray(model.C, float)
    m, N = 6, 18 + 6 * n_buf
    M = np.zeros((N, N))
    M[:12, :12] = Phi
    if n_buf:
        M[:12, N - m:] = gain * Gam
    M[12:18, :12] = -h * C
    M[12:18, 12:18] = np.eye(6)
    for i in range(1, n_buf):
        M[18 + m * i:18 + m * (i + 1), 18 + m * (i - 1):18 + m * i] = np.eye(m)
    return M, Phi, Gam, C


def delayed_loop_matrix(model: AvisModel, gains: GainSet, h: float,
                        delay: int = CONTROLLER_DELAY, gain: float = 1.0) -> np.ndarray:
    """Transition matrix of the sampled loop with ``delay`` steps between sample and force.

    State ``[X_k; v_k; U_{k-1}; ...; U_{k-delay}]``. The controller samples
    ``X_k`` and computes ``U_c = -F X_k + G v_k`` and ``v_{k+1} = v_k + h (r - C X_k)``
    (forward Euler, as the FMU); the plant holds ``gain * U_c`` from ``delay``
    steps earlier over ``[t_k, t_k+1)``. ``gain`` scales every actuator alike
    (the gain margin); ``delay = 0`` is the loop without computation delay.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    delay : int
        Steps from a sample to the force it gives.
    gain : float
        Uniform actuator gain.
    """
    delay = _steps("delay", delay)
    Kc = np.hstack([-gains.F, gains.G])                        # U_c = Kc [X; v]
    if delay == 0:
        M, Phi, Gam, C = _loop_with_buffer(model, h, 0, gain)
        M[:12, :] += gain * Gam @ Kc
        return M
    M, *_ = _loop_with_buffer(model, h, delay, gain)
    M[18:24, :18] = Kc
    return M


def predictor_loop_matrix(model: AvisModel, gains: GainSet, h: float,
                          extra: int = 0, gain: float = 1.0) -> np.ndarray:
    """The loop with a one-step state predictor in the controller (the route not taken).

    At ``t_k`` the controller predicts ``X_k+1 = Phi X_k + Gamma U_sent`` from its
    last command and sends ``U = -F X_k+1 + G v_k+1``, which the plant applies
    over ``[t_k+1, t_k+2)``; ``extra`` more steps of communication delay make the
    plant apply it that much later, and ``gain`` scales every actuator alike. For
    ``extra = 0``, ``gain = 1`` and the nominal plant the loop equals the loop
    without delay. State ``[X; v; U_k-1 .. U_k-1-extra]``.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    extra : int
        Extra communication delay [steps].
    gain : float
        Uniform actuator gain.
    """
    extra = _steps("extra", extra)
    M, Phi, Gam, C = _loop_with_buffer(model, h, 1 + extra, gain)
    F, G = gains.F, gains.G
    # U = -F (Phi X + Gam U_sent) + G (v - h C X), U_sent the newest buffered command
    M[18:24, :12] = -F @ Phi - h * G @ C
    M[18:24, 12:18] = G
    M[18:24, 18:24] = -F @ Gam
    return M


def spectral_radius(model: AvisModel, gains: GainSet, h: float,
                    delay: int = CONTROLLER_DELAY, gain: float = 1.0,
                    predictor: bool = False) -> float:
    """Largest eigenvalue magnitude of the loop (< 1: stable).

    :func:`delayed_loop_matrix`, or with ``predictor`` :func:`predictor_loop_matrix`
    with ``delay - 1`` extra steps (the predictor covers the first step).

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    delay : int
        Steps of delay.
    gain : float
        Uniform actuator gain.
    predictor : bool
        With the one-step predictor.
    """
    M = (predictor_loop_matrix(model, gains, h, delay - CONTROLLER_DELAY, gain) if predictor
         else delayed_loop_matrix(model, gains, h, delay, gain))
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def delay_margin_steps(model: AvisModel, gains: GainSet, h: float,
                       own_delay: int = CONTROLLER_DELAY, max_extra: int = 20,
                       predictor: bool = False) -> int:
    """Extra communication delay [steps] on top of ``own_delay`` that keeps the loop stable.

    The loop must be stable for every extra delay ``0..margin``; ``-1`` means it
    is unstable already with ``own_delay``.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    own_delay : int
        The controller's own delay [steps].
    max_extra : int
        Largest extra delay tried [steps].
    predictor : bool
        With the one-step predictor instead of the plain delay.
    """
    margin = -1
    for extra in range(max_extra + 1):
        if spectral_radius(model, gains, h, own_delay + extra, predictor=predictor) >= 1.0:
            break
        margin = extra
    return margin


def _boundary(stable, lo: float, hi: float, iters: int = 40) -> float:
    """Bisection between a stable ``lo`` and an unstable ``hi`` (either order)."""
    for _ in range(iters):
        mid = np.sqrt(lo * hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


def gain_margin(model: AvisModel, gains: GainSet, h: float,
                delay: int = CONTROLLER_DELAY, limit: float = 100.0,
                predictor: bool = False) -> tuple[float, float]:
    """Uniform actuator-gain range ``(lo, hi)`` around 1 that keeps the loop stable.

    Found by bisection on the spectral radius, to a relative 1e-10; a bound
    that reaches ``1/limit`` or ``limit`` is reported as that value. ``(nan, nan)``
    if the nominal loop is unstable.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    h : float
        Controller step [s].
    delay : int
        Steps of delay.
    limit : float
        Largest gain factor searched.
    predictor : bool
        With the one-step predictor.
    """
    def stable(k):
        return spectral_radius(model, gains, h, delay, k, predictor) < 1.0

    if not stable(1.0):
        return float("nan"), float("nan")
    # march out by factors of 1.25 to the first unstable point, then bisect
    out = []
    for direction in (1.0 / 1.25, 1.25):
        k = 1.0
        while True:
            nxt = k * direction
            if not (1.0 / limit <= nxt <= limit):
                out.append(1.0 / limit if direction < 1 else limit)
                break
            if not stable(nxt):
                out.append(_boundary(stable, k, nxt))
                break
            k = nxt
    return float(out[0]), float(out[1])


def max_stable_step(model: AvisModel, gains: GainSet, delay: int = CONTROLLER_DELAY,
                    h_min: float = 1e-5, h_max: float = 0.1) -> float:
    """Largest communication step ``h`` such that every step in ``[h_min, h]`` is stable.

    Scanned on a logarithmic grid of 5 % steps from ``h_min``, then refined by
    bisection to a relative 1e-9 below the first unstable grid point.

    Parameters
    ----------
    model : AvisModel
        The table.
    gains : GainSet
        The gain set.
    delay : int
        Steps of delay.
    h_min, h_max : float
        Range of steps searched [s].
    """
    def stable(h):
        return spectral_radius(model, gains, h, delay) < 1.0

    if not stable(h_min):
        return 0.0
    h = h_min
    while h < h_max:
        nxt = min(h * 1.05, h_max)
        if not stable(nxt):
            return float(_boundary(stable, h, nxt, iters=30))
        h = nxt
    return float(h_max)
