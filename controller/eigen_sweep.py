"""run_batch's grouped path: many weight settings over many steps, runs of exact jumps
computed a window of steps at a time in the eigenbasis of each group's Hessian
(docs/controller.md, "Many weight settings").

A group shares ``H = V diag(lam) V^T`` (``aE`` does not enter it). In the eigenbasis
``z = V^T u`` the exact jump of a step (docs/controller.md, "Exact jump") is diagonal::

    c_t = lam z_t + w_t + aE eV,   z_{t+1} = z_t - m c_t      (w_t = V^T lin_t, eV = V^T e,
                                                             m = s_mk, the jump's weights)

so the jumps of W steps cost a few passes over the rows, and the W states come back to
``u = V z`` in one (W S_g x 3N)(3N x 3N) product per group: the operator is packed once
for many rows, where a step-by-step jump packs ``M_K`` for a few (ten rows ran at a third
of the speed of the plain iterations' products). Each step of the window then gets the
exact tests on its own ``u_j`` and ``delta_j = u_j - u_{j+1}`` (the ball, test 1b, test 2);
the window is kept up to its first step that fails, and the setting runs that step's K
plain iterations. Window lengths double (up to :data:`MAX_WINDOW`) while they pass whole.

A setting in the plain iterations is tested for a jump one step at a time
(``delta = M_K g_0`` from its cached ``H u``), but only where iteration 1 of the step is
clip-free (known from ``H u`` at the end of the previous step; a clip there rules the jump
out) and at the steps that are multiples of its period, which doubles with each failed test
up to :data:`MAX_PERIOD` and is 1 again after a jump. All tests are sufficient, so a
setting never jumps a step that ``run`` iterates; skipping a test only costs time (the plain
iterations give the same result to rounding).

The figures of a jumped step come from the window (J is quadratic with Hessian H)::

    J = z . (c - lam z / 2) + ||d_t - y_des||^2     (z, c at the step's end, with w_t)
    kkt = ||c||  when eta ||c|| <= min(u, 1 - u) (no clip acts on u - eta g), else from g = V c
"""

from __future__ import annotations

import numpy as np

from .core import kkt_residual, regulariser_matrix
from .loop import _jump_parts, _PlainColumns, _segment_rho, _segment_test

#: The longest window of speculated jumps (steps).
MAX_WINDOW = 64

#: The longest test period of a setting in the plain iterations (steps).
MAX_PERIOD = 32

#: Bytes of one (settings x window x 3N) array of a window's work: a chunk of settings
#: small enough that its arrays stay in cache.
_CHUNK_BYTES = 1 << 20

#: Bytes for the eigenbasis linear terms ``w_t`` of a block of steps (all groups).
_W_BLOCK_BYTES = 32 << 20


def _group_spans(rg):
    """``(group, start, stop)`` of each run of equal values in the sorted ``rg``."""
    if not len(rg):
        return []
    cut = np.flatnonzero(np.diff(rg)) + 1
    starts, stops = np.r_[0, cut], np.r_[cut, len(rg)]
    return [(int(rg[a]), int(a), int(b)) for a, b in zip(starts, stops)]


#: Up to this many rows a group's product runs row by row: OpenBLAS multiplies one row by a
#: (180 x 180) matrix in ~7 us, but two to eight rows as a matrix product in ~50 us (it
#: packs the operator first).
_ROW_BY_ROW = 5


def _times(rows, rg, ops, transpose):
    """``rows[i] @ ops[rg[i]]`` (``.T`` with ``transpose``) for rows sorted by group: one
    product per group, or one per row for a few rows (:data:`_ROW_BY_ROW`)."""
    out = np.empty_like(rows)
    for g, a, b in _group_spans(rg):
        op = ops[g].T if transpose else ops[g]
        if b - a <= _ROW_BY_ROW:
            for i in range(a, b):
                np.matmul(rows[i], op, out=out[i])
        else:
            np.matmul(rows[a:b], op, out=out[a:b])
    return out


def _kkt_free(umin, umax, step):
    """True where the step ``u - eta g`` (``step = eta ||g||``) cannot leave the box (the
    ball around u), so that the projected-gradient norm (kkt) is ``||g||`` itself."""
    return (umin >= step) & (umax <= 1.0 - step)


def grouped_part(rows, chunk_groups, gid, key_list, Q2, lapd, Lin, c0, C_hat, D, Wt, etas,
                 e, adj, K, X0, pwv, record, dt):
    """The whole time loop for the settings ``rows`` (sorted by group) of the groups
    ``chunk_groups``; returns ``(power, J, kkt, u_final, jumps[, u, y])`` for them."""
    T, m3 = D.shape
    n3 = Q2.shape[0]
    S = len(rows)
    groups = list(chunk_groups)
    G = len(groups)
    local = {q: j for j, q in enumerate(groups)}
    rg = np.array([local[q] for q in gid[rows]], dtype=np.intp)  # each setting's group

    # per group: the eigenbasis, the jump's weights and test 1b's constant
    V = np.zeros((G, n3, n3))
    lam, m = np.zeros((G, n3)), np.zeros((G, n3))
    rho = np.zeros(G)
    jump_g = np.zeros(G, dtype=bool)
    Mk = np.zeros((G, n3, n3))                  # M_K = V diag(m) V^T, for the one-step test
    for j, q in enumerate(groups):
        aUc, aUb, eta_q = key_list[q]
        parts = _jump_parts(Q2 + regulariser_matrix(adj, n3 // 3, (aUc, aUb, 0.0)), eta_q, K)
        if parts is None:
            continue
        V[j], m[j] = parts[0], parts[1]
        lam[j] = parts[3] / eta_q
        rho[j] = _segment_rho(parts[3], K)
        Mk[j] = (V[j] * m[j]) @ V[j].T
        jump_g[j] = True
    absV = np.abs(V)
    decay = 1.0 - lam * m                       # (1 - x)^K: c at a jump's end over c
    eV = np.einsum("gij,i->gj", V, e)           # V^T e, per group

    aE = Wt[rows, 2]
    eta_r = etas[rows]
    aEeV_r = aE[:, None] * eV[rg]
    aE_e = aE[:, None] * e[None, :]
    can_jump = jump_g[rg]

    Xs = X0[rows].astype(float)                 # each setting's u at its position
    pos = np.zeros(S, dtype=np.intp)            # the next step each setting computes
    running = np.zeros(S, dtype=bool)           # jumping, a window at a time
    win = np.ones(S, dtype=np.intp)             # its next window's length
    period = np.ones(S, dtype=np.intp)          # its test period in the plain iterations
    no_test = np.full(S, -1, dtype=np.intp)     # a step its window already failed at
    maybe = np.ones(S, dtype=bool)              # no clip in iteration 1 of its next step
    HXs = np.empty((S, n3))                     # H u of the settings in the plain iterations

    pc = _PlainColumns(Q2, lapd, Wt[rows], eta_r, dt)
    pc64 = (pc if np.dtype(dt) == np.float64
            else _PlainColumns(Q2, lapd, Wt[rows], eta_r, np.dtype(float)))
    PW, Jt, KK = np.empty((S, T)), np.empty((S, T)), np.empty((S, T))
    Us = np.empty((S, T, n3)) if record else None
    Ys = np.empty((S, T, m3)) if record else None
    n_jumps = np.zeros(S, dtype=np.intp)

    B = int(np.clip(_W_BLOCK_BYTES // (8 * max(1, G) * n3), 2 * MAX_WINDOW, 4096))
    blk = {"t0": -B, "W": None}

    def w_block(t):
        """``w_t = V^T lin_t`` for every group, for a block of steps from t."""
        blk["t0"] = t
        blk["W"] = np.matmul(Lin[t:t + B][None], V)          # (G, B', n3)

    def lin_cols(t, idx):
        """The linear terms ``lin_t + aE e`` of the settings ``idx`` as columns (3N, n)."""
        return Lin[t][:, None] + e[:, None] * aE[idx][None, :]

    def figures(t, pl, X, Lt):
        """J, kkt, power (and u, y) of step t for the settings ``pl`` whose end states are
        the columns of ``X`` (``Lt`` their linear terms ``lin_t + aE e``), from the Hessian
        product (float64); caches ``H u`` and whether iteration 1 of the next step is
        clip-free (``maybe``) for the one-step test."""
        HX = pc64.grad(X, None, pl, np.empty_like(X))
        g = HX + Lt
        Jt[pl, t] = np.einsum("is,is->s", X, 0.5 * HX + Lt) + c0[t]
        KK[pl, t] = kkt_residual(X.T, g.T, eta_r[pl])
        PW[pl, t] = pwv @ X
        if record:
            Us[pl, t] = X.T
            Ys[pl, t] = X.T @ C_hat.T + D[t]
        HXs[pl] = HX.T
        if t + 1 < T:   # iteration 1 of the next step: a clip there rules its jump out
            g += (Lin[t + 1] - Lin[t])[:, None]
            v = X - eta_r[pl][None, :] * g
            maybe[pl] = (v.min(axis=0) >= 0.0) & (v.max(axis=0) <= 1.0)

    def window(t, idx, W):
        """Speculate W jumps from step t for the settings ``idx`` (sorted, all at step t),
        test each, and keep each setting's prefix that passes. Returns the prefix lengths.
        The figures are written for all W steps: a step past the prefix is computed again
        later (plain or by the next window), which overwrites them."""
        n = idx.size
        gi = rg[idx]
        o = t - blk["t0"]
        Bt = blk["W"][gi, o:o + W]                           # (n, W, n3): w_t ...
        Bt += aEeV_r[idx][:, None, :]                        # ... + aE eV
        lam_i, m_i = lam[gi], m[gi]
        Zt = np.empty((n, W + 1, n3))
        Ct = np.empty((n, W, n3))
        Zt[:, 0] = _times(Xs[idx], gi, V, False)             # V^T u
        tmp = np.empty((n, n3))
        for j in range(W):                                   # the jumps, diagonal
            c = Ct[:, j]
            np.multiply(lam_i, Zt[:, j], out=c)
            c += Bt[:, j]
            np.multiply(m_i, c, out=tmp)
            np.subtract(Zt[:, j], tmp, out=Zt[:, j + 1])
        U = _times(Zt.reshape(-1, n3), np.repeat(gi, W + 1), V, True).reshape(n, W + 1, n3)
        umin, umax = U.min(axis=2), U.max(axis=2)            # (n, W + 1)
        dz = Ct * m_i[:, None, :]                            # the jumps, V^T basis
        r = np.sqrt(np.einsum("ijk,ijk->ij", dz, dz))        # (n, W)
        ok = ((umin[:, :W] >= r) & (umax[:, :W] <= 1.0 - r)).ravel()   # the ball
        more = np.flatnonzero(~ok & (r.ravel() > 0.0))
        if more.size:                                        # test 1b, on u_j and delta_j
            si, sj = np.divmod(more, W)
            um = U[si, sj]
            seg = _segment_test(um, um - U[si, sj + 1], r.ravel()[more], rho[gi[si]])
            ok[more[seg]] = True
            more, si, sj, um = more[~seg], si[~seg], sj[~seg], um[~seg]
        if more.size:                                        # test 2
            g = _times(Ct[si, sj], gi[si], V, True)
            v = um - eta_r[idx[si], None] * g
            inside = (v.min(axis=1) >= 0.0) & (v.max(axis=1) <= 1.0)
            more, si, um = more[inside], si[inside], um[inside]
            bound = _times(np.abs(dz.reshape(-1, n3)[more]), gi[si], absV, True)
            ok[more[np.all((bound <= um) & (bound <= 1.0 - um), axis=1)]] = True
        ok = ok.reshape(n, W)
        L = np.where(ok.all(axis=1), W, np.argmin(ok, axis=1))
        # the figures of the W steps, from the state at each step's end
        C1 = Ct * decay[gi][:, None, :]                      # g at the end, V^T basis
        Z1 = Zt[:, 1:]
        U1 = U[:, 1:]
        steps = slice(t, t + W)
        Bt += C1
        Jt[idx, steps] = 0.5 * np.einsum("ijk,ijk->ij", Z1, Bt) + c0[steps]
        PW[idx, steps] = U1 @ pwv
        cn = np.sqrt(np.einsum("ijk,ijk->ij", C1, C1))
        et = eta_r[idx][:, None] * cn
        free = _kkt_free(umin[:, 1:], umax[:, 1:], et)
        bi, bj = np.nonzero(~free & (np.arange(W)[None, :] < L[:, None]))
        if bi.size:                                          # a clip acts on u - eta g
            g = _times(C1[bi, bj], gi[bi], V, True)
            cn[bi, bj] = kkt_residual(U1[bi, bj], g, eta_r[idx[bi]])
        KK[idx, steps] = cn
        if record:
            Us[idx, steps] = U1
            Ys[idx, steps] = U1 @ C_hat.T + D[steps]
        moved = L > 0
        Xs[idx[moved]] = U[np.flatnonzero(moved), L[moved]]
        pos[idx] = t + L
        n_jumps[idx] += L
        return L

    def speculate(t, idx, lengths):
        """:func:`window` for the jumping settings ``idx`` at step t, by window length, in
        chunks of settings whose arrays fit in cache; then each one's next window (twice as
        long), or, where a window failed, the plain iterations from the failed step."""
        for W in np.unique(lengths):
            sel = idx[lengths == W]
            W = int(min(W, T - t, blk["t0"] + blk["W"].shape[1] - t))
            per = max(1, _CHUNK_BYTES // (8 * (W + 1) * n3))
            for a in range(0, sel.size, per):
                part = sel[a:a + per]
                L = window(t, part, W)
                whole = L == W
                win[part[whole]] = min(2 * W, MAX_WINDOW)
                stop = part[~whole]
                running[stop] = False
                period[stop] = 1
                no_test[stop] = t + L[~whole]

    def step_test(t, idx):
        """The one-step exact test (the ball, test 1b, test 2) for settings ``idx`` of the
        plain iterations at step t (iteration 1 is clip-free: ``maybe``), from their cached
        ``H u``: those that pass jump (``u - M_K g_0``) and start jumping in windows; a
        failure doubles the setting's test period."""
        gi = rg[idx]
        u = Xs[idx]
        g0 = HXs[idx] + Lin[t][None, :] + aE_e[idx]
        delta = _times(g0, gi, Mk, False)
        r = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        ok = (u.min(axis=1) >= r) & (u.max(axis=1) <= 1.0 - r)
        more = np.flatnonzero(~ok & (r > 0.0))
        if more.size:                                        # test 1b
            seg = _segment_test(u[more], delta[more], r[more], rho[gi[more]])
            ok[more[seg]] = True
            more = more[~seg]
        if more.size:                                        # test 2
            c = _times(g0[more], gi[more], V, False)         # V^T g_0
            bound = _times(m[gi[more]] * np.abs(c), gi[more], absV, True)
            um = u[more]
            ok[more[np.all((bound <= um) & (bound <= 1.0 - um), axis=1)]] = True
        j = idx[ok]
        if j.size:
            Xs[j] = u[ok] - delta[ok]
            n_jumps[j] += 1
            pos[j] = t + 1
            running[j] = True
            win[j] = 2
            period[j] = 1
            figures(t, j, np.ascontiguousarray(Xs[j].T), lin_cols(t, j))
        fail = idx[~ok]
        period[fail] = np.minimum(2 * period[fail], MAX_PERIOD)

    if T:   # H u of the start, and whether step 0's iteration 1 is clip-free
        HXs[:] = pc64.grad(np.ascontiguousarray(Xs.T), None, slice(None), np.empty((n3, S))).T
        v = Xs - eta_r[:, None] * (HXs + Lin[0][None, :] + aE_e)
        maybe[:] = (v.min(axis=1) >= 0.0) & (v.max(axis=1) <= 1.0)
    for t in range(T):
        if blk["W"] is None or t >= blk["t0"] + blk["W"].shape[1]:
            w_block(t)
        act = pos == t
        idx = np.flatnonzero(act & running)
        if idx.size:
            # a window may not run past the block of w_t
            room = blk["t0"] + blk["W"].shape[1] - t
            if room < MAX_WINDOW and room < T - t:
                w_block(t)
            speculate(t, idx, win[idx])
        idx = np.flatnonzero((pos == t) & ~running & can_jump & maybe & (no_test != t)
                             & (t % period == 0))
        if idx.size:
            step_test(t, idx)
        pl = np.flatnonzero(pos == t)           # the rest: the step's K plain iterations
        if pl.size:
            Lt = lin_cols(t, pl)
            Xc = pc.iterate(np.ascontiguousarray(Xs[pl].T, dtype=dt), Lt.astype(dt, copy=False),
                            K, pl).astype(float, copy=False)
            Xs[pl] = Xc.T
            figures(t, pl, Xc, Lt)
            pos[pl] = t + 1
    out = (PW, Jt, KK, Xs.copy(), n_jumps)
    return out + ((Us, Ys) if record else ())
