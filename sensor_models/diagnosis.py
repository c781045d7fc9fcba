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
rows and measures what they explain on the held-out rows: a smooth time trend, a linear
function of the current and previous commands, a cubic in the predicted level, and a step.
:func:`noise_floor` estimates the sensor noise from differences of consecutive residuals
within runs of identical commands (robust median absolute deviation).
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


def noise_floor(R: np.ndarray, U: np.ndarray) -> float | None:
    """Noise std from residual differences within runs of identical commands (MAD / sqrt 2).

    Differences that are exactly zero (a clipped reading) are left out. None when the log
    has fewer than 20 repeated commands.
    """
    same = np.all(U[1:] == U[:-1], axis=1)
    if same.sum() < 20:
        return None
    d = (R[1:] - R[:-1])[same].ravel()
    d = d[d != 0.0]
    if d.size < 20:
        return None
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.4826 * mad / math.sqrt(2.0)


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


def diagnose(fitter: Fitter, specs: dict[str, dict], *, light: np.ndarray | None = None) -> dict[str, Any]:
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
        from .model import SensorModel

        lib = [{"name": n, "params": p} for n, p in specs.items() if not n == "step_change"]
        m = SensorModel(ctx, [s for s in lib if s["name"] in ("latency", "dimming_curve", "thermal_droop")],
                        checked=True)
        L = d.U
        for e in m._stage(0, 40):
            L = e.forward(L, m.params[e.name], d.t, ctx)
        prof = {}
        for k in range(3):
            sel = ch == k
            Zb = np.stack([(L @ ctx.C_by_angle[b].T)[:, cols[sel]].ravel()
                           for b in range(ctx.C_by_angle.shape[0])], axis=1)
            r = R[:, sel].ravel()
            A = Zb
            B = A.shape[1]
            # neighbouring bands are nearly collinear: penalise curvature of the profile
            D2 = np.diff(np.eye(B), 2, axis=0)
            lam = 1e-2 * np.trace(A.T @ A) / B
            beta = np.linalg.solve(A.T @ A + lam * (D2.T @ D2) + 1e-9 * lam * np.eye(B), A.T @ r)
            prof[CHANNELS[k]] = beta.tolist()
        out["vs_angle"] = {"theta_deg": ctx.theta_deg.tolist(), "beta": prof}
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
    out["noise_floor"] = noise_floor(R, d.U)
    return out


# ---------------------------------------------------------------------------------------
# generic structure tests (library-free) for the honesty check
# ---------------------------------------------------------------------------------------
def _fit_eval(X: np.ndarray, R: np.ndarray, train: np.ndarray, test: np.ndarray,
              ridge: float = 1e-6) -> tuple[float, float]:
    """Fit R ~ X on train rows (ridge), return (fraction of held-out SSE explained, z)."""
    A = X[train]
    lam = ridge * max(np.trace(A.T @ A) / A.shape[1], 1e-300)
    W = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ R[train])
    Rn = R[test] - X[test] @ W
    sse0 = float((R[test] ** 2).sum())
    return 1.0 - float((Rn ** 2).sum()) / max(sse0, 1e-300), heldout_z(R[test], Rn)


def structure_tests(fitter: Fitter, specs: dict[str, dict]) -> dict[str, dict[str, float]]:
    """What generic models explain of the held-out residual (fraction of SSE, z)."""
    d = fitter.data
    R = fitter.residual(specs)
    P = fitter.predict(specs)[:, fitter.cols]
    tr, te = d.train, d.test
    tau = 2 * (d.t - d.t[0]) / max(d.t[-1] - d.t[0], 1e-9) - 1
    out = {}
    # smooth time trend: Legendre degree 0..6 per channel
    X = np.polynomial.legendre.legvander(tau, 6)
    f, z = _fit_eval(X, R, tr, te)
    out["time_trend"] = {"explained": f, "z": z}
    # linear in current and previous commands (all channels share the design)
    Up = np.vstack([np.zeros((1, d.U.shape[1])), d.U[:-1]])
    X = np.c_[np.ones(len(d.t)), d.U, Up]
    f, z = _fit_eval(X, R, tr, te, ridge=1e-3)
    out["inputs"] = {"explained": f, "z": z}
    # cubic in predicted level, per channel
    ex_sse, base_sse, Rn_all = 0.0, 0.0, np.zeros_like(R[te])
    for i in range(R.shape[1]):
        p = P[:, i]
        s = max(float(np.std(p)), 1e-12)
        x = (p - p.mean()) / s
        Xi = np.c_[np.ones_like(x), x, x ** 2, x ** 3]
        A = Xi[tr]
        w = np.linalg.lstsq(A, R[tr, i], rcond=None)[0]
        Rn_all[:, i] = R[te, i] - Xi[te] @ w
    sse0 = float((R[te] ** 2).sum())
    out["level"] = {"explained": 1.0 - float((Rn_all ** 2).sum()) / max(sse0, 1e-300),
                    "z": heldout_z(R[te], Rn_all)}
    # a step at one time (closed form over training rows)
    from .fitting import PROBES

    trial = PROBES["step_change"].screen(fitter, specs)
    Rn = fitter.residual(trial)
    out["step"] = {"explained": 1.0 - float((Rn[te] ** 2).sum()) / max(sse0, 1e-300),
                   "z": heldout_z(R[te], Rn[te]), "t_c": trial["step_change"]["t_c"]}
    return out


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
