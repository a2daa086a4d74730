"""Frequency estimates from sampled records: steady-state sine fits and the H1 transmissibility."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["SineEstimate", "steady_sine", "h1_estimate"]


class SineEstimate(NamedTuple):
    """A steady-state sine amplitude from the last two windows of a record.

    ``amplitude`` is the fit over the last window, ``previous`` over the window before
    it; ``change_dB`` compares them; ``stderr`` is the amplitude's standard error from
    the residual's spectrum near the frequency. ``settled`` holds when the two windows
    agree to ``tol_dB`` (or, in a noisy record, within three standard errors);
    ``below_noise`` when a noisy record's amplitude is under three standard errors (then
    only ``amplitude + 3 stderr`` bounds it).

    Parameters
    ----------
    amplitude, previous : float
        Amplitudes of the last and the previous window.
    change_dB : float
        ``20 log10(amplitude / previous)``.
    stderr : float
        Standard error of ``amplitude``.
    settled, below_noise : bool
        See above.
    window_s : float
        Length of each window [s].
    """

    amplitude: float
    previous: float
    change_dB: float
    stderr: float
    settled: bool
    below_noise: bool
    window_s: float


def _sine_fit(t, y, freqs):
    """Least-squares amplitudes of ``freqs`` (with an offset) and their standard errors,
    from the residual's spectrum near each frequency (coloured noise included)."""
    w = 2 * np.pi * np.asarray(freqs, float)
    X = np.column_stack([np.sin(np.outer(t, w)), np.cos(np.outer(t, w)), np.ones(t.size)])
    c, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ c
    k = w.size
    amp = np.hypot(c[:k], c[k:2 * k])
    n = t.size
    R2 = np.abs(np.fft.rfft(r)) ** 2
    fbin = np.fft.rfftfreq(n, t[1] - t[0])
    se = np.empty(k)
    for i, f in enumerate(freqs):
        j = int(np.argmin(np.abs(fbin - f)))
        near = [m for m in range(max(1, j - 8), min(R2.size, j + 9)) if abs(m - j) > 1]
        # var(a) = S(f) / T for a one-sided PSD S = 2 |R|^2 dt / n of the residual
        se[i] = np.sqrt(2.0 * np.mean(R2[near])) / n if near else 0.0
    return amp, se


def steady_sine(t, y, freqs, window_s: float = 2.0, tol_dB: float = 0.02,
                noisy: bool = True) -> list:
    """Steady-state amplitude of each frequency in ``y`` (a sine or a sum of sines).

    The last two windows of the record, each ``window_s`` rounded up to whole periods
    of every frequency where they share a period of at most ``window_s`` (1, 2, 5 and
    10 Hz share 1 s), are fitted jointly by least squares (sines, cosines and an
    offset); a transient still decaying shows as a change between them. The standard
    error comes from the residual's spectrum around each frequency; ``noisy`` lets
    a change within three standard errors count as settled (for a run with noise; a
    noise-free run must agree to ``tol_dB``).

    Parameters
    ----------
    t, y : array_like
        Equally spaced times [s] and the response.
    freqs : sequence of float
        The excitation's frequencies [Hz].
    window_s : float
        Shortest window [s].
    tol_dB : float
        Largest change between the windows of a settled amplitude [dB].
    noisy : bool
        The record carries noise (see above).
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    freqs = [float(f) for f in freqs]
    period = _common_period(freqs)
    base = period if period is not None and period <= window_s else 1.0 / min(freqs)
    W = base * np.ceil(window_s / base - 1e-9)
    t_end = t[-1] + (t[1] - t[0])
    if t_end - t[0] < 2 * W - 1e-9:
        raise ValueError(f"record of {t_end - t[0]:.6g} s is shorter than two windows of "
                         f"{W:.6g} s")
    last = t >= t_end - W - 1e-9
    prev = (t >= t_end - 2 * W - 1e-9) & ~last
    a2, se2 = _sine_fit(t[last], y[last], freqs)
    a1, se1 = _sine_fit(t[prev], y[prev], freqs)
    out = []
    for i in range(len(freqs)):
        with np.errstate(divide="ignore", invalid="ignore"):
            change = float(20 * np.log10(a2[i] / a1[i]))
        within_noise = noisy and abs(a2[i] - a1[i]) <= 3 * np.hypot(se1[i], se2[i])
        settled = bool(within_noise or abs(change) <= tol_dB)
        out.append(SineEstimate(float(a2[i]), float(a1[i]), change, float(se2[i]), settled,
                                bool(noisy and a2[i] < 3 * se2[i]), float(W)))
    return out


def _common_period(freqs, tol: float = 1e-9):
    """The shortest period shared by all ``freqs`` if they are multiples of a common
    frequency of at least 0.1 Hz (``None`` otherwise)."""
    for n in range(1, 1001):
        f0 = min(freqs) / n
        if f0 < 0.1:
            return None
        if all(abs(f / f0 - round(f / f0)) < tol * f / f0 for f in freqs):
            return 1.0 / f0
    return None


def h1_estimate(x, y, fs: float, nperseg: int):
    """Multiple-input H1 estimate of ``Y = H X`` with Welch averaging.

    Hann-windowed segments of ``nperseg`` samples, half-overlapping, mean removed;
    ``H = S_yx S_xx^-1`` per frequency and the multiple coherence of each output,
    ``gamma^2 = S_yx S_xx^-1 S_xy / S_yy`` (1: the output is all explained by the
    inputs; noise uncorrelated with them lowers it, and leaves ``H`` unbiased).

    Parameters
    ----------
    x : array_like, shape (n, n_in)
        The inputs (uncorrelated with each other for a well-posed estimate).
    y : array_like, shape (n, n_out)
        The outputs.
    fs : float
        Sample rate [Hz].
    nperseg : int
        Segment length [samples].

    Returns
    -------
    f : ndarray, shape (nf,)
        Frequencies [Hz] (from the first bin above zero).
    H : ndarray, shape (nf, n_out, n_in)
        The frequency response.
    coherence : ndarray, shape (nf, n_out)
        Multiple coherence per output.
    n_avg : int
        Segments averaged.
    """
    x = np.atleast_2d(np.asarray(x, float).T).T
    y = np.atleast_2d(np.asarray(y, float).T).T
    n = x.shape[0]
    if y.shape[0] != n or nperseg < 8 or nperseg > n:
        raise ValueError(f"need x, y of equal length >= nperseg >= 8, got {n}, "
                         f"{y.shape[0]}, {nperseg}")
    win = np.hanning(nperseg + 1)[:-1]             # periodic Hann
    hop = nperseg // 2
    starts = range(0, n - nperseg + 1, hop)
    nf = nperseg // 2 + 1
    Sxx = np.zeros((nf, x.shape[1], x.shape[1]), complex)
    Syx = np.zeros((nf, y.shape[1], x.shape[1]), complex)
    Syy = np.zeros((nf, y.shape[1]))
    for s in starts:
        X = np.fft.rfft((x[s:s + nperseg] - x[s:s + nperseg].mean(axis=0)) * win[:, None],
                        axis=0)
        Y = np.fft.rfft((y[s:s + nperseg] - y[s:s + nperseg].mean(axis=0)) * win[:, None],
                        axis=0)
        Sxx += X[:, :, None] * X.conj()[:, None, :]
        Syx += Y[:, :, None] * X.conj()[:, None, :]
        Syy += np.abs(Y) ** 2
    H = np.linalg.solve(Sxx[1:].transpose(0, 2, 1), Syx[1:].transpose(0, 2, 1)
                        ).transpose(0, 2, 1)       # H Sxx = Syx
    explained = np.einsum("fij,fij->fi", H, Syx[1:].conj()).real
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.clip(np.where(Syy[1:] > 0, explained / Syy[1:], 0.0), 0.0, 1.0)
    f = np.fft.rfftfreq(nperseg, 1.0 / fs)[1:]
    return f, H, coh, len(starts)
