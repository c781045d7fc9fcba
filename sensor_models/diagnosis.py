"""Residual diagnosis: where and how the measured log departs from the model.

All quantities use the residual ``r = y_measured - y_predicted`` over the observed sensor
channels. Views (each a JSON-serialisable dict entry, plotted by :func:`plot`):

* per sensor and channel: held-out RMSE and mean bias;
* against the predicted level (quantile bins, per channel r, g, b);
* against the commanded level per LED channel k (mean command of channel k over fixtures,
  one curve per (sensor channel j, LED channel k): a slope off the diagonal j != k is
  crosstalk, a curve on the diagonal a dimming-curve error);
* against time and against on-time (seconds since the room was last fully dark);
* cross-channel structure: correlation of the r, g, b residuals and the regression of
  residual channel j on predicted channel k;
* against incidence angle: least-squares coefficients ``beta_b`` of the residual on each
  angle band's share of the reading, ``z_b = C_by_angle[b] l`` (with a small curvature
  penalty across bands, which are nearly collinear) -- a sensor less sensitive than
  modelled at large angles shows ``beta_b < 0`` there;
* whiteness: autocorrelation of the held-out residual within its time blocks (lags 1..20,
  Ljung-Box Q over lags 1..10 per channel) and its lagged cross-correlation with the change
  of the predicted reading (latency shows as a peak at a positive lag).

:func:`structure_tests` fits generic, library-free models to the residual on the training
rows and measures what they explain on the held-out rows (:mod:`.findings` turns them
into located findings). The noise floor is :mod:`.noise`'s.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
from scipy import stats

from ..bundle import CHANNELS
from .fitting import Fitter, heldout_z

MAX_LAG = 20
LB_LAGS = 10


def segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous [a, b) runs where ``mask`` is True."""
    m = np.r_[False, mask.astype(bool), False]
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def acf(R: np.ndarray, segs: list[tuple[int, int]], max_lag: int = MAX_LAG) -> tuple[np.ndarray, int]:
    """(K, max_lag+1) autocorrelation per column, pooled within segments; and n used."""
    K = R.shape[1]
    num = np.zeros((K, max_lag + 1))
    den = np.zeros(K)
    n = 0
    for a, b in segs:
        x = R[a:b] - R[a:b].mean(axis=0)
        n += b - a
        den += (x ** 2).sum(axis=0)
        for L in range(max_lag + 1):
            if b - a > L:
                num[:, L] += (x[L:] * x[:b - a - L]).sum(axis=0)
    return num / np.maximum(den, 1e-300)[:, None], n


def _binned(x: np.ndarray, r: np.ndarray, edges: np.ndarray) -> tuple[list, list, list]:
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    centres, means, counts = [], [], []
    for b in range(len(edges) - 1):
        sel = idx == b
        if sel.sum() >= 3:
            centres.append(float(x[sel].mean()))
            means.append(float(r[sel].mean()))
            counts.append(int(sel.sum()))
    return centres, means, counts


def on_time(t: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Seconds since the room was last fully dark (all commands 0) or since the log start."""
    dark = np.all(U <= 0.0, axis=1)
    out = np.zeros(len(t))
    start = t[0]
    for i in range(len(t)):
        if dark[i]:
            start = t[i]
        out[i] = t[i] - start
    return out


def _channel_of(cols: np.ndarray) -> np.ndarray:
    return cols % 3


def diagnose(fitter: Fitter, specs: dict[str, dict], *, noise_floor: float | None = None) -> dict[str, Any]:
    """All residual views for the model ``specs`` (library effects), JSON-serialisable."""
    d = fitter.data
    ctx = fitter.ctx
    cols = fitter.cols
    pred_full = fitter.predict(specs)
    P = pred_full[:, cols]
    R = fitter.Yobs - P
    test = d.test
    ch = _channel_of(cols)
    out: dict[str, Any] = {}
    Rt = R[test]
    out["rmse_test"] = float(np.sqrt(np.mean(Rt ** 2)))
    out["rmse_all"] = float(np.sqrt(np.mean(R ** 2)))
    # per sensor / channel (held-out)
    per = {}
    for i, c in enumerate(cols):
        sid = ctx.sensor_ids[c // 3]
        per.setdefault(sid, {})[CHANNELS[c % 3]] = {
            "rmse": float(np.sqrt(np.mean(Rt[:, i] ** 2))), "bias": float(np.mean(Rt[:, i]))}
    out["per_sensor"] = per
    # vs predicted level
    lv = {}
    for k in range(3):
        sel = ch == k
        x, r = P[:, sel].ravel(), R[:, sel].ravel()
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 11)))
        if len(edges) < 2:
            edges = np.array([x.min(), x.max() + 1e-9])
        c_, m_, n_ = _binned(x, r, edges)
        lv[CHANNELS[k]] = {"level": c_, "mean_residual": m_, "count": n_}
    out["vs_predicted_level"] = lv
    # vs commanded level per LED channel
    cmd = {}
    edges = np.linspace(0.0, 1.0 + 1e-9, 9)
    for k in range(3):
        x = d.U[:, k::3].mean(axis=1)
        for j in range(3):
            r = R[:, ch == j].mean(axis=1)
            c_, m_, n_ = _binned(x, r, edges)
            cmd[f"{CHANNELS[j]}<-{CHANNELS[k]}"] = {"command": c_, "mean_residual": m_}
    out["vs_command"] = cmd
    # vs time and on-time
    tedges = np.linspace(d.t[0], d.t[-1] + 1e-9, 31)
    ot = on_time(d.t, d.U)
    oedges = np.linspace(0, ot.max() + 1e-9, 16) if ot.max() > 0 else np.array([0.0, 1.0])
    out["vs_time"], out["vs_on_time"] = {}, {}
    for k in range(3):
        r = R[:, ch == k].mean(axis=1)
        c_, m_, _ = _binned(d.t, r, tedges)
        out["vs_time"][CHANNELS[k]] = {"t": c_, "mean_residual": m_}
        c_, m_, _ = _binned(ot, r, oedges)
        out["vs_on_time"][CHANNELS[k]] = {"on_time_s": c_, "mean_residual": m_}
    # cross-channel structure (pooled over observed sensors with all 3 channels)
    sensors = sorted({c // 3 for c in cols})
    R3 = np.stack([R[:, [int(np.flatnonzero(cols == 3 * m + k)[0]) for m in sensors]].ravel()
                   for k in range(3)], axis=1)
    P3 = np.stack([P[:, [int(np.flatnonzero(cols == 3 * m + k)[0]) for m in sensors]].ravel()
                   for k in range(3)], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.corrcoef(R3.T)
    out["cross_channel"] = {
        "residual_correlation": np.nan_to_num(corr).tolist(),
        "residual_on_predicted": np.linalg.lstsq(np.c_[P3, np.ones(len(P3))], R3, rcond=None)[0][:3].T.tolist(),
    }
    # vs incidence angle
    if ctx.C_by_angle is not None:
        out["vs_angle"] = angle_profile(fitter, specs, R)
    # whiteness: ACF within held-out blocks, Ljung-Box per channel
    segs = segments(test)
    rho, n = acf(R, segs)
    lags = np.arange(1, LB_LAGS + 1)
    Q = n * (n + 2) * np.sum(rho[:, 1:LB_LAGS + 1] ** 2 / (n - lags)[None, :], axis=1)
    p = stats.chi2.sf(Q, LB_LAGS)
    out["whiteness"] = {
        "acf_mean": rho.mean(axis=0).tolist(), "lag1_mean": float(rho[:, 1].mean()),
        "ljung_box_p_min": float(p.min()), "ljung_box_p_median": float(np.median(p)),
        "fraction_channels_p_below_0.01": float(np.mean(p < 0.01)), "n": int(n),
        "band_2_over_sqrt_n": float(2 / math.sqrt(max(n, 1)))}
    # lagged cross-correlation of residual with the change in predicted reading
    dP = np.vstack([np.zeros((1, P.shape[1])), np.diff(P, axis=0)])
    xc = []
    for L_ in range(-5, 6):
        if L_ >= 0:
            a, b = R[L_:], dP[:len(dP) - L_]
        else:
            a, b = R[:L_], dP[-L_:]
        a = a - a.mean(axis=0)
        b = b - b.mean(axis=0)
        den = math.sqrt(float((a ** 2).sum() * (b ** 2).sum())) or 1.0
        xc.append(float((a * b).sum() / den))
    out["xcorr_dpred"] = {"lags": list(range(-5, 6)), "corr": xc}
    out["noise_floor"] = noise_floor
    return out


def angle_profile(fitter: Fitter, specs: dict[str, dict], R: np.ndarray,
                  rows: np.ndarray | None = None) -> dict[str, Any]:
    """Least-squares coefficients ``beta_b`` of the residual on each angle band's share of
    the reading, ``z_b = C_by_angle[b] l`` (l the model's fixture light), per colour channel,
    with a small curvature penalty across bands (neighbouring bands are nearly collinear)."""
    ctx, cols = fitter.ctx, fitter.cols
    L = fitter.stage_output(specs, "command")
    r_ = np.arange(len(L)) if rows is None else rows
    ch = _channel_of(cols)
    prof = {}
    for k in range(3):
        sel = ch == k
        Zb = np.stack([(L[r_] @ ctx.C_by_angle[b].T)[:, cols[sel]].ravel()
                       for b in range(ctx.C_by_angle.shape[0])], axis=1)
        beta = _angle_solve(Zb, R[r_][:, sel].ravel())
        prof[CHANNELS[k]] = beta.tolist()
    return {"theta_deg": ctx.theta_deg.tolist(), "beta": prof}


def _angle_solve(A: np.ndarray, r: np.ndarray) -> np.ndarray:
    B = A.shape[1]
    D2 = np.diff(np.eye(B), 2, axis=0)
    lam = 1e-2 * np.trace(A.T @ A) / B
    return np.linalg.solve(A.T @ A + lam * (D2.T @ D2) + 1e-9 * max(lam, 1e-300) * np.eye(B), A.T @ r)


# ---------------------------------------------------------------------------------------
# generic structure tests (library-free) for the honesty check
# ---------------------------------------------------------------------------------------
def _fit_eval(X: np.ndarray, R: np.ndarray, train: np.ndarray, test: np.ndarray,
              ridge: float = 1e-6) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Fit R ~ X on train rows (ridge); (fraction of held-out SSE explained, z, W, the
    held-out residual after it)."""
    A = X[train]
    lam = ridge * max(np.trace(A.T @ A) / A.shape[1], 1e-300)
    W = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ R[train])
    Rn = R[test] - X[test] @ W
    sse0 = float((R[test] ** 2).sum())
    return 1.0 - float((Rn ** 2).sum()) / max(sse0, 1e-300), heldout_z(R[test], Rn), W, Rn


def periodogram_peak(R: np.ndarray, t: np.ndarray, U: np.ndarray) -> dict[str, float] | None:
    """The strongest period of the residual that the commands do not share.

    Uniformly spaced logs only (the median spacing; 90 % of the rows on it). The residual's
    linear dependence on the current and previous commands is removed first; then the
    power per frequency is summed over channels, frequencies with fewer than three periods
    in the log are skipped, and the peak must stand 10 x above the median power where the
    commands' own power is no more than 3 x its median (a command frequency is not
    "unrelated"). Returns the frequency and the peak-to-median ratio, or None."""
    if len(t) < 32:
        return None
    dt = float(np.median(np.diff(t)))
    if not dt > 0 or np.mean(np.abs(np.diff(t) - dt) <= 1e-6 * dt) < 0.9:
        return None
    Up = np.vstack([np.zeros((1, U.shape[1])), U[:-1]])
    X = np.c_[np.ones(len(t)), U, Up]
    W = np.linalg.lstsq(X, R, rcond=None)[0]
    x = R - X @ W
    n = len(x)
    pr = (np.abs(np.fft.rfft(x, axis=0)) ** 2).sum(axis=1)
    pu = (np.abs(np.fft.rfft(U - U.mean(axis=0), axis=0)) ** 2).sum(axis=1)
    f = np.fft.rfftfreq(n, dt)
    lo = 3                                   # three periods in the log
    if len(f) <= lo + 4:
        return None

    def local_median(p: np.ndarray, i: int, half: int = 20) -> float:
        a, b = max(lo, i - half), min(len(p), i + half + 1)
        nb = np.r_[p[a:max(a, i - 1)], p[min(b, i + 2):b]]
        return max(float(np.median(nb)) if nb.size else float(np.median(p[lo:])), 1e-300)

    order = lo + np.argsort(-pr[lo:])
    for i in order[:8]:                      # the strongest lines, best first
        i = int(i)
        if pr[i] < 10.0 * local_median(pr, i):
            break
        if pu[i] <= 3.0 * local_median(pu, i):   # not a line of the commands' spectrum
            return {"frequency_hz": float(f[i]), "power_ratio": float(pr[i] / local_median(pr, i))}
    return None


def structure_tests(fitter: Fitter, specs: dict[str, dict], *, with_predictions: bool = False):
    """What generic models explain of the held-out residual (fraction of SSE, z), each
    with what it needs to be located (:mod:`.findings`). With ``with_predictions``, also
    {test: (T, K) the residual it predicts on every row, fitted on the training rows}."""
    from .faults import scan_window

    d = fitter.data
    R = fitter.residual(specs)
    P = fitter.predict(specs)[:, fitter.cols]
    tr, te = d.train, d.test
    tau = 2 * (d.t - d.t[0]) / max(d.t[-1] - d.t[0], 1e-9) - 1
    sse0 = float((R[te] ** 2).sum())
    out: dict[str, dict[str, Any]] = {}
    preds: dict[str, np.ndarray] = {}
    # smooth time trend: Legendre degree 0..6 per channel
    X = np.polynomial.legendre.legvander(tau, 6)
    f, z, W, Rn = _fit_eval(X, R, tr, te)
    preds["time_trend"] = X @ W
    out["time_trend"] = {"explained": f, "z": z,
                         "per_channel": (((R[te] ** 2) - Rn ** 2).sum(0) / max(sse0, 1e-300)).tolist()}
    # linear in current and previous commands (all channels share the design)
    Up = np.vstack([np.zeros((1, d.U.shape[1])), d.U[:-1]])
    X = np.c_[np.ones(len(d.t)), d.U, Up]
    f, z, W, Rn = _fit_eval(X, R, tr, te, ridge=1e-3)
    preds["inputs"] = X @ W
    # which command drives it: per fixture channel c, the rank-1 model R(t) ~ (a + b u_c(t))
    # G[:, c] (G the model's linear response: the readings c lights) -- the spatial pattern
    # tells apart commands that a closed loop moves together
    G = fitter.linear_response(specs)[fitter.cols]                 # (K, 3N)
    g2 = np.maximum((G ** 2).sum(0), 1e-300)
    Q = R @ G                                                      # (T, 3N)
    n3 = d.U.shape[1]
    contrib = np.zeros(n3)
    for c in range(n3):
        A = np.c_[np.ones(len(d.t)), d.U[:, c]]
        coef = np.linalg.lstsq(A, Q[:, c] / g2[c], rcond=None)[0]
        fit_c = A @ coef
        contrib[c] = float(g2[c] * (fit_c ** 2).sum())
    sse_all = max(float((R ** 2).sum()), 1e-300)
    out["inputs"] = {"explained": f, "z": z, "per_command": (contrib / sse_all).tolist(),
                     "per_channel": (((R[te] ** 2) - Rn ** 2).sum(0) / max(sse0, 1e-300)).tolist()}
    # cubic in predicted level, per channel
    Rn_all = np.zeros_like(R[te])
    preds["level"] = np.zeros_like(R)
    for i in range(R.shape[1]):
        p = P[:, i]
        s = max(float(np.std(p)), 1e-12)
        x = (p - p.mean()) / s
        Xi = np.c_[np.ones_like(x), x, x ** 2, x ** 3]
        w = np.linalg.lstsq(Xi[tr], R[tr, i], rcond=None)[0]
        Rn_all[:, i] = R[te, i] - Xi[te] @ w
        preds["level"][:, i] = Xi @ w
    out["level"] = {"explained": 1.0 - float((Rn_all ** 2).sum()) / max(sse0, 1e-300),
                    "z": heldout_z(R[te], Rn_all),
                    "per_channel": (((R[te] ** 2) - Rn_all ** 2).sum(0) / max(sse0, 1e-300)).tolist()}
    # a step at one time (closed form over training rows)
    from .fitting import PROBES

    trial = PROBES["step_change"].screen(fitter, specs)
    Rn = fitter.residual(trial)
    preds["step"] = R - Rn
    where = PROBES["step_change"].screen(fitter, specs, rows="all")["step_change"]  # located on all rows
    out["step"] = {"explained": 1.0 - float((Rn[te] ** 2).sum()) / max(sse0, 1e-300),
                   "z": heldout_z(R[te], Rn[te]), "t_c": where["t_c"],
                   "amplitude": where["amplitude"]}
    # a window on one sensor (located on all rows; judged on the held-out rows inside it)
    best = None
    ctx = fitter.ctx
    Pr = fitter.stage_output(specs, "reading")[:, fitter.cols]
    for m in sorted({int(c) // 3 for c in fitter.cols}):
        k = [int(fitter.pos[3 * m + j]) for j in range(3)]
        res = scan_window(R[:, k], Pr[:, k])
        if res and (best is None or res[0] > best[0]):
            best = (res[0], m, res[1], res[2], res[3], k)
    if best is not None:
        _, m, a, b, fac, k = best
        on = np.zeros(len(d.t), bool)
        on[a:b] = True
        # factors from the training rows inside the window, judged on held-out rows
        Rn = R[te].copy()
        ftr = np.ones(3)
        preds["window"] = np.zeros_like(R)
        for j, kk in enumerate(k):
            sel = on & tr
            den = float((Pr[sel, kk] ** 2).sum())
            ftr[j] = 1.0 + (float((R[sel, kk] * Pr[sel, kk]).sum()) / den if den > 0 else 0.0)
            Rn[:, kk] = R[te, kk] - (ftr[j] - 1.0) * Pr[te, kk] * on[te]
            preds["window"][:, kk] = (ftr[j] - 1.0) * Pr[:, kk] * on
        t = d.t
        out["window"] = {"explained": 1.0 - float((Rn ** 2).sum()) / max(sse0, 1e-300),
                         "z": heldout_z(R[te], Rn), "sensor": ctx.sensor_ids[m],
                         "t_on": float(t[a]) if a == 0 else float(0.5 * (t[a - 1] + t[a])),
                         "t_off": float(t[-1]) if b >= len(t) else float(0.5 * (t[b - 1] + t[b])),
                         "factor": fac.tolist()}
    # incidence angle: residual on each band's share of the reading, per colour channel
    if ctx.C_by_angle is not None:
        L = fitter.stage_output(specs, "command")
        ch = _channel_of(fitter.cols)
        Rn = R[te].copy()
        beta = {}
        preds["angle"] = np.zeros_like(R)
        for kc in range(3):
            sel = np.flatnonzero(ch == kc)
            Zb = np.stack([(L @ ctx.C_by_angle[b].T)[:, fitter.cols[sel]] for b in range(ctx.C_by_angle.shape[0])], axis=-1)
            bt = _angle_solve(Zb[tr].reshape(-1, Zb.shape[-1]), R[tr][:, sel].ravel())
            Rn[:, sel] = R[te][:, sel] - Zb[te] @ bt
            preds["angle"][:, sel] = Zb @ bt
            beta[CHANNELS[kc]] = bt.tolist()
        out["angle"] = {"explained": 1.0 - float((Rn ** 2).sum()) / max(sse0, 1e-300),
                        "z": heldout_z(R[te], Rn), "theta_deg": ctx.theta_deg.tolist(), "beta": beta}
    # a period the commands do not share
    pk = periodogram_peak(R, d.t, d.U)
    if pk is not None:
        w = 2 * np.pi * pk["frequency_hz"] * d.t
        X = np.c_[np.sin(w), np.cos(w)]
        Rc = R - R[tr].mean(axis=0)          # the oscillation, not the level
        f, z, W, Rn = _fit_eval(X, Rc, tr, te)
        f = 1.0 - float((Rn ** 2).sum()) / max(sse0, 1e-300)
        z = heldout_z(R[te], Rn)
        preds["periodic"] = X @ W
        amp = np.hypot(W[0], W[1])
        out["periodic"] = {"explained": f, "z": z, **pk, "amplitude": amp.tolist(),
                           "span": _active_span(d.t, X, Rc, W, pk["frequency_hz"])}
    return (out, preds) if with_predictions else out


def explain_sequence(fitter: Fitter, specs: dict[str, dict], *, threshold: float,
                     z_min: float, min_size: float = 0.0, most: int = 4):
    """Explain the residual of ``specs`` away one structure at a time: run every test, take
    the one that explains most (share >= ``threshold``, z > ``z_min``, and what it predicts
    at least ``min_size`` RMS on some reading channel: smaller structure changes no
    decision), subtract what it predicts, and test again on what is left (at most ``most``
    times). Returns the tests of the first pass (the final residual's) and [(kind, test,
    share of the original held-out residual)] in the order found."""
    sse0 = max(float((fitter.residual(specs, "test") ** 2).sum()), 1e-300)
    first, found = None, []
    shift = np.zeros_like(fitter.Yobs)
    try:
        for _ in range(most):
            fitter.shift = shift
            tests, preds = structure_tests(fitter, specs, with_predictions=True)
            if first is None:
                first = tests
            sig = {k: v for k, v in tests.items() if v["explained"] >= threshold and v["z"] > z_min
                   and float(np.sqrt(np.mean(preds[k] ** 2, axis=0)).max()) >= min_size}
            if not sig:
                break
            best = max(sig, key=lambda k: sig[k]["explained"])
            rem = float((fitter.residual(specs, "test") ** 2).sum())
            share = tests[best]["explained"] * rem / sse0
            same = [i for i, (k, _, _) in enumerate(found) if k == best]
            if same:  # more of a shape already found (a windowed oscillation, a second step)
                k, v, sh = found[same[0]]
                found[same[0]] = (k, v, sh + share)
            else:
                found.append((best, tests[best], share))
            shift = shift + preds[best]
    finally:
        fitter.shift = None
    return first, found


def _active_span(t: np.ndarray, S: np.ndarray, R: np.ndarray, W: np.ndarray,
                 frequency_hz: float) -> list[float]:
    """Where a fitted oscillation is present: in windows of three periods (each window's
    mean removed) its least-squares amplitude relative to the whole fit; [t_first, t_last]
    of the windows above half the largest."""
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    win = int(min(n, max(8, round(3.0 / max(frequency_hz * dt, 1e-9)))))
    pat = S @ W                                  # (T, K) the fitted oscillation
    score = []
    for a in range(0, n - win + 1, max(1, win // 3)):
        p = pat[a:a + win] - pat[a:a + win].mean(axis=0)
        r = R[a:a + win] - R[a:a + win].mean(axis=0)
        den = float((p ** 2).sum())
        score.append((a, float((r * p).sum()) / den if den > 0 else 0.0))
    if not score:
        return [float(t[0]), float(t[-1])]
    mx = max(s for _, s in score)
    on = [a for a, s in score if s > 0.5 * mx]
    return [float(t[min(on)]), float(t[min(n - 1, max(on) + win - 1)])]


# ---------------------------------------------------------------------------------------
# plots
# ---------------------------------------------------------------------------------------
_COL = {"r": "tab:red", "g": "tab:green", "b": "tab:blue"}
_STY = {"r": "-", "g": "--", "b": ":"}


def plot_png(diag: dict[str, Any], *, title: str, test_spans=None) -> bytes:
    """Eight-panel residual figure as PNG bytes (Agg backend, no pyplot global state); the
    caller writes it with the rest of its outputs."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(17, 8))  # no tight_layout: fixed margins are much cheaper
    FigureCanvasAgg(fig)
    ax = fig.subplots(2, 4).ravel()
    for k, v in diag["vs_predicted_level"].items():
        ax[0].plot(v["level"], v["mean_residual"], "o-", color=_COL[k], label=k)
    ax[0].set(title="vs predicted level", xlabel="predicted reading", ylabel="mean residual")
    ax[0].legend(fontsize=7)
    for key, v in diag["vs_command"].items():
        j, k = key.split("<-")
        ax[1].plot(v["command"], v["mean_residual"], _STY[k], color=_COL[j], lw=1.2,
                   label=f"sensor {j} vs LED {k}")
    ax[1].set(title="vs commanded level (per LED channel)", xlabel="mean command of LED channel")
    ax[1].legend(fontsize=6, ncol=3)
    for k, v in diag["vs_time"].items():
        ax[2].plot(v["t"], v["mean_residual"], color=_COL[k])
    for a, b in (test_spans or []):
        ax[2].axvspan(a, b, color="0.9", zorder=0)
    ax[2].set(title="vs time (grey: held-out blocks)", xlabel="t (s)")
    for k, v in diag["vs_on_time"].items():
        ax[3].plot(v["on_time_s"], v["mean_residual"], "o-", color=_COL[k], ms=3)
    ax[3].set(title="vs on-time", xlabel="s since room last dark")
    if "vs_angle" in diag:
        th = diag["vs_angle"]["theta_deg"]
        for k, b in diag["vs_angle"]["beta"].items():
            ax[4].plot(th, b, "o-", color=_COL[k], ms=3)
        ax[4].axhline(0, color="k", lw=0.5)
        ax[4].set(title="vs incidence angle: residual per unit band light", xlabel="theta (deg)")
    else:
        ax[4].set_title("no angle-resolved transport")
    a1 = diag["whiteness"]["acf_mean"]
    ax[5].bar(range(len(a1)), a1, color="0.4")
    bnd = diag["whiteness"]["band_2_over_sqrt_n"]
    ax[5].axhline(bnd, color="r", lw=0.6, ls="--")
    ax[5].axhline(-bnd, color="r", lw=0.6, ls="--")
    ax[5].set(title=f"ACF (held-out), lag-1 {diag['whiteness']['lag1_mean']:.2f}", xlabel="lag")
    xc = diag["xcorr_dpred"]
    ax[6].bar(xc["lags"], xc["corr"], color="0.4")
    ax[6].set(title="xcorr residual vs change of prediction", xlabel="lag (samples)")
    sids = list(diag["per_sensor"])
    x = np.arange(len(sids))
    for i, k in enumerate(CHANNELS):
        vals = [diag["per_sensor"][s].get(k, {}).get("rmse", np.nan) for s in sids]
        ax[7].bar(x + (i - 1) * 0.27, vals, 0.27, color=_COL[k])
    nf = diag.get("noise_floor")
    if nf:
        ax[7].axhline(nf, color="k", ls="--", lw=0.8, label="noise floor")
        ax[7].legend(fontsize=7)
    ax[7].set_xticks(x, sids, rotation=90, fontsize=6)
    ax[7].set(title="held-out RMSE per sensor")
    for a in ax[:4]:
        a.axhline(0, color="k", lw=0.5)
    fig.suptitle(f"{title}: held-out RMSE {diag['rmse_test']:.4g}")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.09, top=0.9, wspace=0.28, hspace=0.38)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72)
    return buf.getvalue()
