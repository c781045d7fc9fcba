"""What stays unexplained, located: which sensors, fixtures, channels and times.

:func:`locate` turns the search's probes and the generic structure tests
(:func:`.diagnosis.structure_tests`) into ``unexplained_findings`` -- a list of
``{kind, sensors, fixtures, channels, t_start, t_end, share_of_residual, evidence}`` -- and
one sentence each for report.md ("residual is driven by command u.F05.b (94 %), seen at
S04-S06 blue"; "S06 reads 0.6x between t = 151 s and t = 218 s").

Kinds: ``command`` (a linear function of the commands explains it: a wiring, transport or
colour error of a form the library does not have), ``window`` (one sensor's gain changes
between two times), ``step`` (every channel shifts at one time: a light switched on or
off), ``periodic`` (a period the commands do not have: a flickering light), ``angle`` (the
residual follows the incidence angle of the light: an angular response of another shape),
``level`` (the readings bend with their own level: a nonlinear sensor), ``time_trend`` (a
slow drift) and ``excess`` (above the noise floor with none of these shapes).
``share_of_residual`` is the fraction of the held-out squared residual the finding's model
(fitted on the training rows) explains.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..bundle import CHANNELS
from .base import Context

COLOUR = {"r": "red", "g": "green", "b": "blue"}
#: a structure test counts when it explains this share of the held-out residual with z > Z
Z_STRUCTURE = 4.0


def _sensor_range(ids: list[str]) -> str:
    """'S04-S06' for consecutive ids in bundle order, else 'S01, S04'."""
    return ", ".join(ids[:6]) + (" ..." if len(ids) > 6 else "")


def _top(values: np.ndarray, names: list[str], cover: float = 0.8, most: int = 6) -> list[int]:
    """Indices of the largest values that together reach ``cover`` of the positive total."""
    v = np.maximum(np.asarray(values, float), 0.0)
    tot = float(v.sum())
    if tot <= 0:
        return []
    out, acc = [], 0.0
    for i in np.argsort(-v):
        if v[i] <= 0 or len(out) >= most:
            break
        out.append(int(i))
        acc += float(v[i])
        if acc >= cover * tot:
            break
    return out


def _channels_words(chs: list[str]) -> tuple[list[str], str]:
    """(sensor ids, 'S04-S06 blue') from reading channel names y.S04.b ..."""
    sens = []
    cols = set()
    for c in chs:
        _, sid, k = c.split(".")
        if sid not in sens:
            sens.append(sid)
        cols.add(k)
    colour = "/".join(COLOUR[k] for k in CHANNELS if k in cols)
    return sens, f"{_sensor_range(sens)} {colour}".strip()


def _finding(kind, share, *, sensors=(), fixtures=(), channels=(), t_start=None, t_end=None,
             evidence=None, words=""):
    return {"kind": kind, "sensors": list(sensors), "fixtures": list(fixtures),
            "channels": list(channels), "t_start": t_start, "t_end": t_end,
            "share_of_residual": float(share), "evidence": evidence or {}, "words": words}


def _per_channel(fitter, per: list[float]) -> list[str]:
    ctx = fitter.ctx
    idx = _top(np.asarray(per), [])
    return [ctx.channel_name(int(fitter.cols[i])) for i in idx]


def locate(fitter, probes: list[dict], found: list[tuple[str, dict, float]], ctx: Context, *,
           excess: dict | None, untried: frozenset = frozenset()) -> list[dict[str, Any]]:
    """The findings (see module docstring), in the order they explain the residual away.
    ``found``: [(test kind, test, share)] from :func:`.diagnosis.explain_sequence`;
    ``probes``: the probes the search kept (with the ``share`` each explains), reported
    when no test of their kind was found; ``excess``: {"ratio", "per_channel"} when the
    held-out residual is above the noise floor. ``untried``: library effects that were not
    candidates (a command finding suggests the ones it looks like)."""
    out: list[dict] = []
    if found:  # the probes' structure is among what the tests explain away
        probes = []
    for pr in probes:
        if pr["name"] == "step_change":
            amp = np.asarray(pr["params"]["amplitude"], float)
            mag = np.abs(amp).sum(axis=1)
            top = _top(mag, ctx.sensor_ids, 0.8, 4)
            share = pr.get("share", 0.0)
            t_c = float(pr["params"]["t_c"])
            words = (f"a step change at t = {t_c:.4g} s: readings shift and stay shifted, most at "
                     + ", ".join(f"{ctx.sensor_ids[i]} ({'+' if amp[i].sum() >= 0 else '-'}{mag[i] / 3:.3g})"
                                 for i in top)
                     + " (mean over r, g, b) -- like a light source switching on or off during "
                       "the log (a light leak, a door, an unlogged lamp)")
            out.append(_finding("step", max(share, 0.0), sensors=[ctx.sensor_ids[i] for i in top],
                                t_start=t_c, evidence={"amplitude": amp.tolist(), "probe": "step_change"},
                                words=words))
        elif pr["name"] == "sensor_window":
            for w in pr["params"]["windows"]:
                fac = float(np.mean(w["factor"]))
                words = (f"{w['sensor']} reads {fac:.2g}x between t = {w['t_on']:.4g} s and "
                         f"t = {w['t_off']:.4g} s (something shaded or lit it then; add occlusion "
                         "to --effects to model it)")
                out.append(_finding("window", max(pr.get("share", 0.0), 0.0), sensors=[w["sensor"]],
                                    channels=[f"y.{w['sensor']}.{k}" for k in CHANNELS],
                                    t_start=w["t_on"], t_end=w["t_off"],
                                    evidence={"factor": w["factor"], "probe": "sensor_window"},
                                    words=words))
        elif pr["name"] == "level_nonlinearity":
            xk = np.asarray(pr["params"]["knots"], float)
            vk = np.asarray(pr["params"]["values"], float)
            worst = int(np.argmax(np.abs(vk).max(axis=1)))
            i = int(np.argmax(np.abs(vk[worst])))
            share = pr.get("share", 0.0)
            words = ("a nonlinearity of the readings with their own level (largest in channel "
                     f"{CHANNELS[worst]}: {vk[worst, i]:+.3g} at a predicted reading of "
                     f"{xk[worst, i]:.3g}; curve per channel in diagnostics.json 'probes') -- like "
                     "a nonlinear sensor or ADC response")
            out.append(_finding("level", max(share, 0.0), channels=[CHANNELS[worst]],
                                evidence={"knots": xk.tolist(), "values": vk.tolist(),
                                          "probe": "level_nonlinearity"}, words=words))
    for kind, v, share in found:
        f = None
        if kind == "inputs":
            ncmd = np.asarray(v["per_command"])
            top = _top(ncmd, [], 0.8, 4)
            cmds = [ctx.channel_name(i, "u") for i in top]
            chs = _per_channel(fitter, v["per_channel"])
            sens, where = _channels_words(chs)
            fx = []
            for c in cmds:
                fid = c.split(".")[1]
                if fid not in fx:
                    fx.append(fid)
            tot = max(float(np.maximum(ncmd, 0).sum()), 1e-300)
            ideas = [w for w, ok in (
                (f"{fx[0]} and {fx[1]} wired to each other's addresses (address_swap)",
                 "address_swap" in untried and len(fx) >= 2),
                (f"a dead, stuck or capped LED channel {cmds[0] if cmds else ''} (channel_fault)",
                 "channel_fault" in untried and bool(cmds)),
                ("lumen depreciation (drift)", "drift" in untried)) if ok]
            hint = ("; it looks like " + " or ".join(ideas) + ", which were not tried (add them "
                    "to --effects)") if ideas else ""
            drivers = (", ".join(f"{c} ({100 * max(ncmd[i], 0) / tot:.0f} %)" for c, i in zip(cmds, top))
                       if cmds else f"the commands jointly ({100 * share:.0f} % of it)")
            words = (f"residual is driven by command {drivers}, seen at {where} -- a transport "
                     f"or colour error of a form the library does not have{hint}")
            f = _finding("command", share, sensors=sens, fixtures=fx, channels=cmds + chs,
                         evidence={"share_per_command": {c: float(ncmd[i] / tot) for c, i in zip(cmds, top)}},
                         words=words)
        elif kind == "window":
            fac = float(np.mean(v["factor"]))
            words = (f"{v['sensor']} reads {fac:.2g}x between t = {v['t_on']:.4g} s and "
                     f"t = {v['t_off']:.4g} s (something shaded or lit it then)")
            f = _finding("window", share, sensors=[v["sensor"]],
                         channels=[f"y.{v['sensor']}.{k}" for k in CHANNELS],
                         t_start=v["t_on"], t_end=v["t_off"], evidence={"factor": v["factor"]},
                         words=words)
        elif kind == "step":
            amp = np.asarray(v["amplitude"], float)
            mag = np.abs(amp).sum(axis=1)
            top = _top(mag, ctx.sensor_ids, 0.8, 4)
            words = (f"a step change at t = {v['t_c']:.4g} s: readings shift and stay shifted, most at "
                     + ", ".join(f"{ctx.sensor_ids[i]} ({'+' if amp[i].sum() >= 0 else '-'}{mag[i] / 3:.3g})"
                                 for i in top)
                     + " (mean over r, g, b) -- like a light source switching on or off during "
                       "the log (a light leak, a door, an unlogged lamp)")
            f = _finding("step", share, sensors=[ctx.sensor_ids[i] for i in top], t_start=v["t_c"],
                         evidence={"amplitude": amp.tolist()}, words=words)
        elif kind == "periodic":
            amp = np.asarray(v["amplitude"], float)
            idx = _top(amp, [], 0.8, 6)
            chs = [ctx.channel_name(int(fitter.cols[i])) for i in idx]
            sens, where = _channels_words(chs)
            fz = v["frequency_hz"]
            words = (f"readings oscillate with a period of {1 / fz:.3g} s ({fz:.3g} Hz, a frequency "
                     f"the commands do not have) between t = {v['span'][0]:.4g} s and "
                     f"t = {v['span'][1]:.4g} s, most at {where} (amplitude up to "
                     f"{amp.max():.3g}) -- like a flickering light")
            f = _finding("periodic", share, sensors=sens, channels=chs, t_start=v["span"][0],
                         t_end=v["span"][1], evidence={"frequency_hz": fz, "period_s": 1 / fz,
                                                       "amplitude_max": float(amp.max())}, words=words)
        elif kind == "angle":
            th = np.asarray(v["theta_deg"])
            B = np.array([v["beta"][k] for k in CHANNELS])
            i = np.unravel_index(int(np.argmax(np.abs(B))), B.shape)
            side = "near the sensor axis" if th[i[1]] < 45 else "at large incidence angles"
            words = (f"the residual follows the incidence angle of the light (residual per unit "
                     f"band light {B[i]:+.2g} at {th[i[1]]:.0f} deg, channel {CHANNELS[i[0]]}: the "
                     f"sensor reads {'less' if B[i] < 0 else 'more'} than modelled {side}) -- an "
                     "angular response the model does not have (add angular_response to "
                     "--effects, or give a measured table)")
            f = _finding("angle", share, channels=list(CHANNELS),
                         evidence={"theta_deg": th.tolist(), "beta": v["beta"]}, words=words)
        elif kind == "level":
            chs = _per_channel(fitter, v["per_channel"])
            sens, where = _channels_words(chs)
            words = (f"a nonlinearity in the reading level (a cubic in the predicted reading "
                     f"explains {100 * share:.0f} %), most at {where}")
            f = _finding("level", share, sensors=sens, channels=chs, words=words)
        elif kind == "time_trend":
            chs = _per_channel(fitter, v["per_channel"])
            sens, where = _channels_words(chs)
            words = (f"a slow drift over time at {where} (a smooth trend explains "
                     f"{100 * share:.0f} % of the held-out residual)")
            f = _finding("time_trend", share, sensors=sens, channels=chs,
                         t_start=float(fitter.data.t[0]), t_end=float(fitter.data.t[-1]), words=words)
        if f is not None:
            out.append(f)
    if excess is not None and not out:
        chs = _per_channel(fitter, excess["per_channel"])
        sens, where = _channels_words(chs)
        words = (f"residual {excess['ratio']:.2f} x the noise floor without a simple generic shape, "
                 f"largest at {where}")
        out.append(_finding("excess", 0.0, sensors=sens, channels=chs,
                            evidence={"rmse_over_noise_floor": excess["ratio"]}, words=words))
    return out


def summary_words(findings: list[dict]) -> str:
    return "; ".join(f["words"] for f in findings)
