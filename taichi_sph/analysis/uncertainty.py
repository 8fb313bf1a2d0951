"""Confidence intervals of time averages taken from a correlated time series (numpy only).

Two estimators of the variance of a time average:

* the integrated autocorrelation time tau (tau = 1 + 2 sum_t rho(t), so that var(mean) = tau var(x) / N),
  summed up to Sokal's automatic window: the smallest M with M >= c tau(M);
* batch means: the series cut into n consecutive batches, whose means are nearly independent once a batch
  is several tau long; for a function of several averages (a ratio, a profile fit, a force balance) the
  jackknife over the same batches, which for a plain mean gives the batch-means variance exactly.

The rule for the number of batches: batches at least BATCH_TAUS tau long, at most MAX_BATCHES of them and at
least MIN_BATCHES; an interval counts as reliable when the series spans RELIABLE_TAUS tau (twenty batches
of five tau). For AR(1), a batch L samples long underestimates var(mean) by about tau / (2 L), so batches of
5 tau give an interval about 5% too narrow.
"""
from __future__ import annotations

import functools
import math

import numpy as np

LEVEL = 0.95
SOKAL_WINDOW = 5.0    # c of the automatic window M >= c tau(M) (Sokal 1997, sec. 3; as in emcee, Foreman-Mackey et al. 2013)
BATCH_TAUS = 5.0      # shortest batch, in autocorrelation times
MAX_BATCHES = 32      # beyond about 30 batches the interval hardly narrows (Schmeiser 1982, Oper. Res. 30, 556)
MIN_BATCHES = 4
# tau is estimated well once N >= 50 tau (emcee docs, Foreman-Mackey et al. 2013), but below 100 tau Sokal's tau is
# still biased low (the mean is estimated too): stopping at the first N >= 50 tau covers 89.5% of AR(1) series,
# at 100 tau 94% (benchmarks/averaging_uncertainty.py --stop-rule)
RELIABLE_TAUS = 100.0


@functools.lru_cache(maxsize=256)
def ar1(phi: float, n: int, replicas: int, seed: int) -> np.ndarray:
    """``replicas`` stationary AR(1) series x_t = phi x_{t-1} + e_t, e_t ~ N(0, 1), started in equilibrium: a series
    of known integrated autocorrelation time (1 + phi)/(1 - phi), to check the estimators and the stopping rule."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((replicas, n))
    x = np.empty_like(e)
    x[:, 0] = e[:, 0] / math.sqrt(1 - phi * phi)
    for t in range(1, n):
        x[:, t] = phi * x[:, t - 1] + e[:, t]
    return x


def student_quantile(dof: float, level: float = LEVEL) -> float:
    """Two-sided quantile of Student's t with ``dof`` degrees of freedom: P(|T| <= q) = level (scipy is not a
    dependency). With t = sqrt(dof) tan(s), P(0 <= T <= t) = C int_0^s cos(s')^(dof - 1) ds', a smooth
    bounded integrand on [0, pi/2]: integrated on a fine grid and inverted by interpolation."""
    if not dof > 0:
        return math.nan
    dof = min(dof, 1e5)  # beyond: the normal quantile (1.960)
    log_c = math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2) - 0.5 * math.log(math.pi)
    s = np.linspace(0.0, 0.5 * math.pi, 20001)
    f = np.exp(log_c + (dof - 1) * np.log(np.maximum(np.cos(s), 1e-300)))
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (s[1] - s[0]) * (f[1:] + f[:-1]))])
    return math.sqrt(dof) * math.tan(float(np.interp(0.5 * level, cumulative, s)))


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """Normalised autocorrelation rho(t), t = 0 .. N-1, of a series (mean removed), by FFT with zero padding."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    y = x - x.mean()
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(y, size)
    acov = np.fft.irfft(spectrum * np.conj(spectrum), size)[:n] / n  # biased estimator: positive definite
    return acov / acov[0] if acov[0] > 0 else np.zeros(n)


def integrated_autocorrelation_time(x: np.ndarray, c: float = SOKAL_WINDOW) -> tuple[float, int]:
    """(tau, M): tau(M) = 1 + 2 sum_{t=1}^{M} rho(t) with Sokal's automatic window, the smallest M with
    M >= c tau(M) (Sokal 1997, "Monte Carlo methods in statistical mechanics", sec. 3); in samples.
    Its relative standard error is about sqrt(2 (2M + 1) / N) (Madras & Sokal 1988). (nan, 0) for fewer
    than 4 samples; a constant series has tau = 1."""
    n = len(x)
    if n < 4:
        return math.nan, 0
    rho = autocorrelation(x)
    if rho[0] == 0.0:
        return 1.0, 0
    taus = 1.0 + 2.0 * np.cumsum(rho[1:])
    windows = np.arange(1, n)
    ok = windows >= c * taus
    m = int(np.argmax(ok)) if ok.any() else n - 2  # no window fits: the whole series (tau is then a lower bound)
    return float(max(taus[m], 1.0 / n)), m + 1


def autocorrelation_interval(x: np.ndarray, level: float = LEVEL) -> dict:
    """Mean of ``x`` and the half-width of its ``level`` interval from tau: q sqrt(tau var(x) / N), q the
    Student quantile at N / tau - 1 degrees of freedom (the effective number of independent samples)."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    tau, window = integrated_autocorrelation_time(x)
    if not math.isfinite(tau):
        return {"mean": float(x.mean()) if n else math.nan, "half_width": math.nan, "tau": tau, "window": window,
                "effective_samples": math.nan}
    effective = n / tau
    q = student_quantile(max(effective - 1.0, 1.0), level)
    return {"mean": float(x.mean()), "half_width": q * math.sqrt(tau * x.var() / n), "tau": tau, "window": window,
            "effective_samples": effective}


def batch_count(samples: int, tau: float, batch_length: int = 1) -> int:
    """The number of batches for ``samples`` samples (grouped in units of ``batch_length`` samples) with
    autocorrelation time ``tau`` [samples]: batches at least BATCH_TAUS tau long, at most MAX_BATCHES, at
    least MIN_BATCHES (shorter batches then; reliable() says so); 0 where even MIN_BATCHES cannot be made."""
    units = samples // batch_length
    if units < MIN_BATCHES:
        return 0
    per_batch = max(1, math.ceil(BATCH_TAUS * tau / batch_length)) if math.isfinite(tau) else units
    return int(min(MAX_BATCHES, units, max(MIN_BATCHES, units // per_batch)))


def reliable(samples: int, tau: float, window: int) -> bool:
    """Whether the series is long enough for its interval to be trusted: N >= RELIABLE_TAUS tau, and N >=
    RELIABLE_TAUS / SOKAL_WINDOW times Sokal's window M. A window found normally has M ~ c tau, so the two
    agree; on a series too short to show its correlation the estimated rho sums to zero over all lags (the
    mean is removed) and tau(M) collapses at a window near N: the second condition rejects that."""
    return math.isfinite(tau) and samples >= RELIABLE_TAUS * max(tau, window / SOKAL_WINDOW)


def batch_means_interval(x: np.ndarray, batches: int | None = None, level: float = LEVEL) -> dict:
    """Mean and ``level`` half-width by the method of batch means (Schmeiser 1982, Oper. Res. 30, 556):
    ``batches`` consecutive equal batches (default: the rule of batch_count with tau from Sokal's window);
    the first N mod batches samples are left out of both. Half-width q s_b / sqrt(n), s_b the standard
    deviation of the batch means, q Student's at n - 1."""
    x = np.asarray(x, dtype=np.float64)
    if batches is None:
        batches = batch_count(len(x), integrated_autocorrelation_time(x)[0])
    if batches < 2:
        return {"mean": float(x.mean()) if len(x) else math.nan, "half_width": math.nan, "batches": batches}
    length = len(x) // batches
    means = x[len(x) - batches * length:].reshape(batches, length).mean(axis=1)
    half = student_quantile(batches - 1, level) * means.std(ddof=1) / math.sqrt(batches)
    return {"mean": float(means.mean()), "half_width": float(half), "batches": batches}


def jackknife_half_width(replicas, level: float = LEVEL):
    """``level`` half-width of an estimate from its n leave-one-batch-out replicas theta_(i) (arrays of one
    shape, stacked on axis 0): q sqrt((n - 1) / n sum (theta_(i) - mean)^2), q Student's at n - 1 (Quenouille-
    Tukey jackknife; Efron & Stein 1981). For a mean over equal batches it is the batch-means half-width.
    nan where fewer than 2 replicas or a replica is not finite."""
    r = np.asarray(replicas, dtype=np.float64)
    n = r.shape[0] if r.ndim else 0
    if n < 2:
        return np.full(r.shape[1:], np.nan) if r.ndim > 1 else math.nan
    spread = np.sqrt((n - 1) / n * np.sum((r - r.mean(axis=0)) ** 2, axis=0))
    half = student_quantile(n - 1, level) * spread
    return half if r.ndim > 1 else float(half)


def replica_intervals(stats: dict, measure) -> dict:
    """The 95% half-width of every number ``measure(stats)`` returns (e.g. analysis.channel.checks), from the
    jackknife replicas stored in a channel run's /statistics ("jackknife_NAME" datasets: row i is NAME with
    batch i left out; scalars as 1D datasets); 0 for a number no average changes (a sample count); empty
    where the run has fewer than 2 replicas (a run written before the intervals, or one far too short)."""
    p = stats["profiles"]
    full = measure(stats)
    numbers = [k for k, v in full.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    prefix = "jackknife_"
    names = [k[len(prefix):] for k in p if k.startswith(prefix)]
    n = min((len(p[prefix + k]) for k in names), default=0)
    if n < 2:
        return {}
    values = {k: [] for k in numbers}
    for i in range(n):
        replica = {"profiles": dict(p), "scalars": dict(stats["scalars"])}
        for k in names:
            table = "profiles" if k in p else "scalars"
            replica[table][k] = p[prefix + k][i] if table == "profiles" else float(p[prefix + k][i])
        out = measure(replica)
        for k in numbers:
            values[k].append(out[k])
    return {k: jackknife_half_width(v) for k, v in values.items()}
