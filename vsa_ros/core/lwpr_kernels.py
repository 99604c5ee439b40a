"""
Compiled kernels of :mod:`vsa_ros.core.lwpr`: one update, the predictions, the batch prediction.

Plain loops over the receptive fields (RFs), their inputs and PLS projections, compiled by numba
(``nopython``, ``cache=True``, ``nogil=True``; style.md rule 1), that follow the reference C
library (Klanke and Vijayakumar, 1.2.6) equation by equation; every step names the section of
lwpr-reference.md it implements, and every expression keeps the C code's association order,
so on the golden traces the state follows the reference to rounding (test_lwpr_golden.py).

State: one float64 array ``st`` of shape (n_out, n_rows, capacity); output d's RF j is the
column ``st[d, :, j]`` and a field of shape (a, b) occupies a*b consecutive rows from its first
row ``lay[F_...]`` (lwpr.py ``_layout``; order of :data:`FIELDS`).  ``counts[0, d]`` is the
number of RFs of output d, ``counts[1, d]`` how many were pruned.  ``par`` holds the scalar
parameters at the ``P_...`` indices, then norm_in (n_in), norm_out (n_out), init_D, init_M and
init_alpha (n_in x n_in each, row-major).  ``stats`` is [n_data, mean_x (n_in), var_x (n_in)]
of the raw inputs.

All signatures are given, so importing this module compiles them, or with a warm cache (numba
writes it to ``__pycache__`` beside this file, or to NUMBA_CACHE_DIR / the user's cache
directory when that is not writable) loads them; scripts/setup_venv.sh imports it once after
installing, so that a node does not compile at its start.  The kernels release the GIL: a
thread that learns does not hold up the executor's other threads.
"""

import math

from numba import njit, prange
import numpy as np

#: Fields of an RF in the order of their rows (lwpr.py ``_layout`` gives their sizes).
FIELDS = ('c', 'mean_x', 'beta0', 'var_x', 'D', 'M', 'alpha', 'b', 'h', 'U', 'P', 'SSXres',
          'SXresYres', 'beta', 'SSs2', 'SSYres', 'H', 'r', 'sum_w', 'sum_e_cv2', 'n_data',
          'lambda', 's', 'sum_e2', 'SSp', 'n_reg', 'trustworthy')
(F_C, F_MEAN_X, F_BETA0, F_VAR_X, F_D, F_M, F_ALPHA, F_B, F_H, F_U, F_P, F_SSXRES,
 F_SXRESYRES, F_BETA, F_SSS2, F_SSYRES, F_H_CV, F_R_CV, F_SUM_W, F_SUM_E_CV2, F_N_DATA,
 F_LAMBDA, F_S, F_SUM_E2, F_SSP, F_N_REG, F_TRUST) = range(len(FIELDS))

#: Scalar parameters at the head of ``par`` (booleans as 0.0 / 1.0).
PARAMS = ('w_gen', 'w_prune', 'init_lambda', 'tau_lambda', 'lambda_c', 'init_S2',
          'add_threshold', 'meta_rate', 'penalty2', 'gaussian', 'diag_only', 'diag_q',
          'update_D', 'meta', 'prune_on')
(P_W_GEN, P_W_PRUNE, P_INIT_LAMBDA, P_TAU, P_LAM_C, P_INIT_S2, P_ADD_THR, P_META_RATE,
 P_PEN2, P_GAUSS, P_DIAG_ONLY, P_DIAG_Q, P_UPDATE_D, P_META, P_PRUNE_ON) = range(len(PARAMS))
N_PARAMS = len(PARAMS)

W_UPDATE = 0.001        # activation needed to update an RF (§2.10)
INIT_SMALL = 1e-10      # initial sum_w and n_data of a projection (§2.2)

#: Return codes of :func:`update`: done; nothing done for want of a free column (grow, call
#: again); done, but an output has no free column left (grow before the next call); bad input,
#: nothing changed.
OK, NO_ROOM, FULL, BAD_X, BAD_Y = 0, 1, 2, -1, -2

_ST = 'float64[:, :, ::1]'
_KERNEL = {'cache': True, 'nogil': True}


@njit(**_KERNEL)
def _dot(st, row, j, v, n):
    """Return sum_i st[row + i, j] v[i], summed from the first term as the C loops do."""
    acc = st[row, j] * v[0]
    for i in range(1, n):
        acc += st[row + i, j] * v[i]
    return acc


@njit(**_KERNEL)
def _activation(st, j, lay, xn, n, diag_q, dx):
    """
    Return q = dx^T D dx of RF j at xn, dx = xn - c written into ``dx`` (§2.3).

    With a diagonal D the sum runs over D_ii dx_i dx_i; otherwise over columns, as
    lwpr_aux_update_one_T: q = sum_j dx_j (sum_i D_ij dx_i).
    """
    rc = lay[F_C]
    rd = lay[F_D]
    for i in range(n):
        dx[i] = xn[i] - st[rc + i, j]
    if diag_q:
        q = st[rd, j] * dx[0] * dx[0]
        for i in range(1, n):
            q += st[rd + i * n + i, j] * dx[i] * dx[i]
        return q
    q = 0.0
    for jj in range(n):
        t = st[rd + jj, j] * dx[0]
        for i in range(1, n):
            t += st[rd + i * n + jj, j] * dx[i]
        q = dx[jj] * t if jj == 0 else q + dx[jj] * t
    return q


@njit(**_KERNEL)
def _weight(q, gauss):
    """Return the kernel activation w(q) (§2.3): Gaussian exp(-q/2), BiSquare (1 - q/4)^2."""
    if gauss:
        return math.exp(q * -0.5)
    t = 1.0 - 0.25 * q
    if t < 0.0:
        t = 0.0
    return t * t


@njit(**_KERNEL)
def _idbd(st, rb, ra, rh, j, djdm, ddjdmdm, big_t, meta_rate):
    """
    One IDBD step of an element of M (Sutton 1992, with the reference's clips; §2.5).

    Updates b, alpha = exp(b) and the memory h at rows rb, ra, rh of RF j.
    """
    aux = meta_rate * big_t * djdm * st[rh, j]
    if aux > 0.1:
        aux = 0.1
    elif aux < -0.1:
        aux = -0.1
    b = st[rb, j] - aux
    if b > 10.0:
        b = 10.0
    elif b < -10.0:
        b = -10.0
    st[rb, j] = b
    alpha = math.exp(b)
    st[ra, j] = alpha
    aux = 1.0 - alpha * ddjdmdm * big_t
    if aux < 0.0:
        aux = 0.0
    st[rh, j] = st[rh, j] * aux - alpha * big_t * djdm


@njit(**_KERNEL)
def _update_distance_metric(st, j, lay, par, n, n_reg, xn, w, dwdq, ddwdqdq, e_cv, e, wk):
    """
    Take the gradient step on M of RF j (lwpr_aux_update_distance_metric, §2.5).

    Called when derivOk[0] holds.  derivOk of projection r uses lambda of the *first*
    projection (C; MATLAB uses lambda_r, §2.11.4).  ``e_cv`` is the CV residual of the
    projections used, ``e`` the post-update residual.
    """
    rl = lay[F_LAMBDA]
    rnd = lay[F_N_DATA]
    rs = lay[F_S]
    rss = lay[F_SSS2]
    rsecv = lay[F_SUM_E_CV2]
    rhh = lay[F_H_CV]
    rrr = lay[F_R_CV]
    ps = wk[0:n]
    pse = wk[n:2 * n]
    dx = wk[2 * n:3 * n]
    lam0 = st[rl, j]
    two_n = 2.0 * n
    # Leverage h = w sum_r s_r^2 / SSs2_r over the projections with derivOk.
    e_cv2 = e_cv * e_cv
    h = 0.0
    for r in range(n_reg):
        s_r = st[rs + r, j]
        ss2 = st[rss + r, j]
        if st[rnd + r, j] * (1.0 - lam0) > 0.1:
            lev = s_r * s_r / ss2
            ps[r] = s_r / ss2
        else:
            lev = 0.0
            ps[r] = 0.0
        h = lev if r == 0 else h + lev
    h = h * w
    big_w = st[lay[F_SUM_W], j]
    if n_reg == 1:
        big_e = st[rsecv, j]
    elif st[rnd + n_reg - 1, j] > two_n:
        big_e = st[rsecv + n_reg - 1, j]
    else:
        big_e = st[rsecv + n_reg - 2, j]
    # Transient multiplier T = min(1, (sum_e2 / (E + 1e-10))^4).
    big_t = st[lay[F_SUM_E2], j] / (big_e + 1e-10)
    big_t = big_t * big_t
    big_t = big_t * big_t
    if big_t > 1.0:
        big_t = 1.0
    # dJ1/dw = [-E/W + e_cv^2 - sum_r (2 Pse_r H_r + 2 Ps_r^2 r_r)] / W
    dj1 = -big_e / big_w + e_cv2
    for r in range(n_reg):
        pse[r] = e * ps[r]
        dj1 = dj1 - (2.0 * pse[r] * st[rhh + r, j] + 2.0 * ps[r] * ps[r] * st[rrr + r, j])
    dj1 = dj1 / big_w
    w_w = w / big_w
    pen2 = par[P_PEN2]
    meta = par[P_META] != 0.0
    meta_rate = par[P_META_RATE]
    rc = lay[F_C]
    for i in range(n):
        dx[i] = xn[i] - st[rc + i, j]
    ddj1 = 0.0
    if meta:
        # d2J1/dw2 = [2 (e^2 h / w - e_cv^2 / W) + E / W^2 + 4 sum_r (..) H_r] / W
        e2 = e * e
        s_pse = st[rs, j] * pse[0]
        for r in range(1, n_reg):
            s_pse += st[rs + r, j] * pse[r]
        ddj1 = 2.0 * (e2 * h / w - e_cv2 / big_w) + big_e / (big_w * big_w)
        for r in range(n_reg):
            ddj1 = ddj1 + 4.0 * (pse[r] / big_w + ps[r] * s_pse) * st[rhh + r, j]
        ddj1 = ddj1 / big_w
    rm = lay[F_M]
    rd = lay[F_D]
    ra = lay[F_ALPHA]
    rb = lay[F_B]
    rh = lay[F_H]
    if par[P_DIAG_ONLY] != 0.0:
        max_m = abs(st[rm, j])
        for i in range(1, n):
            a = abs(st[rm + i * n + i, j])
            if not a <= max_m:            # max that propagates NaN, as numpy's
                max_m = a
        for i in range(n):
            e_ii = i * n + i
            m_ii = st[rm + e_ii, j]
            d_ii = st[rd + e_ii, j]
            aux = 2.0 * m_ii
            dqdm = dx[i] * dx[i] * aux
            dwdm = dqdm * dwdq
            # dJ/dM = (w/W) dJ2/dM + dJ1/dw dw/dM, dJ2/dM = 4 (gamma/N) M_nn D_nn
            djdm = w_w * (pen2 * d_ii * aux) + dwdm * dj1
            if meta:
                ddwdmdm = ddwdqdq * dqdm * dqdm + 2.0 * dwdq * dx[i] * dx[i]
                ddj2 = pen2 * (2.0 * d_ii + aux * aux)
                ddjdmdm = w_w * ddj2 + ddwdmdm * dj1 + dwdm * dwdm * ddj1
                _idbd(st, rb + e_ii, ra + e_ii, rh + e_ii, j, djdm, ddjdmdm, big_t, meta_rate)
            delta = st[ra + e_ii, j] * big_t * djdm
            # Signed step limit (§2.11.6): only a positive step is limited.
            if delta > 0.1 * max_m:
                st[ra + e_ii, j] = st[ra + e_ii, j] * 0.5
            else:
                st[rm + e_ii, j] = m_ii - delta
            st[rd + e_ii, j] = st[rm + e_ii, j] * st[rm + e_ii, j]
    else:
        mdx = wk[3 * n:4 * n]
        djdm_a = wk[4 * n:4 * n + n * n]
        ddjdmdm_a = wk[4 * n + n * n:4 * n + 2 * n * n]
        max_m = abs(st[rm, j])
        for e_ab in range(1, n * n):
            a = abs(st[rm + e_ab, j])
            if not a <= max_m:
                max_m = a
        for a in range(n):
            mdx[a] = st[rm + a * n, j] * dx[0]          # (M dx)_a
            for b in range(1, n):
                mdx[a] += st[rm + a * n + b, j] * dx[b]
        for a in range(n):
            for m in range(a, n):
                md = st[rm + a * n, j] * st[rd + m, j]    # (M D)_am
                for i in range(1, n):
                    md += st[rm + a * n + i, j] * st[rd + i * n + m, j]
                dqdm = mdx[a] * (2.0 * dx[m])
                dwdm = dqdm * dwdq
                djdm = w_w * ((2.0 * pen2) * md) + dwdm * dj1
                djdm_a[a * n + m] = djdm
                if meta:
                    ddwdmdm = ddwdqdq * dqdm * dqdm + 2.0 * dwdq * dx[m] * dx[m]
                    # sum_i (i == m ? 2 : 1) M_ai^2 over the whole row (zeros below diag)
                    aux1 = st[rm + a * n, j] * st[rm + a * n, j] * (2.0 if m == 0 else 1.0)
                    for i in range(1, n):
                        mai = st[rm + a * n + i, j]
                        aux1 += mai * mai * (2.0 if i == m else 1.0)
                    ddj2 = (2.0 * pen2) * (st[rd + m * n + m, j] + aux1)
                    ddjdmdm_a[a * n + m] = w_w * ddj2 + ddwdmdm * dj1 + dwdm * dwdm * ddj1
        for a in range(n):
            for m in range(a, n):
                e_am = a * n + m
                djdm = djdm_a[e_am]
                if meta:
                    _idbd(st, rb + e_am, ra + e_am, rh + e_am, j, djdm, ddjdmdm_a[e_am], big_t,
                          meta_rate)
                delta = st[ra + e_am, j] * big_t * djdm
                if delta > 0.1 * max_m:
                    st[ra + e_am, j] = st[ra + e_am, j] * 0.5
                else:
                    st[rm + e_am, j] = st[rm + e_am, j] - delta
        # D = M^T M (M upper triangular: terms with i > min(a, b) are zero)
        for a in range(n):
            for b in range(n):
                acc = st[rm + a, j] * st[rm + b, j]
                for i in range(1, min(a, b) + 1):
                    acc += st[rm + i * n + a, j] * st[rm + i * n + b, j]
                st[rd + a * n + b, j] = acc
    # Memory terms of the LOO gradient, for the projections with derivOk:
    # H = lam H + (w / (1 - h)) s e_cv T,  r = lam r + (w^2 e_cv^2 / (1 - h)) s^2 T.
    omh = 1.0 - h
    for r in range(n_reg):
        if st[rnd + r, j] * (1.0 - lam0) > 0.1:
            lam = st[rl + r, j]
            s_r = st[rs + r, j]
            st[rhh + r, j] = lam * st[rhh + r, j] + (w / omh) * s_r * e_cv * big_t
            st[rrr + r, j] = lam * st[rrr + r, j] + (w * w * e_cv2 / omh) * s_r * s_r * big_t


@njit(**_KERNEL)
def _update_rf(st, j, lay, par, n, xn, yn, w, dwdq, ddwdqdq, wk):
    """
    Update RF j with the sample (xn, yn) at activation w; return its fit yp_k (§2.3-2.6).

    update_means, update_regression, update_distance_metric, check_add_projection and the
    n_data / lambda step of lwpr_aux_update_one_T.
    """
    n_reg = int(st[lay[F_N_REG], j])
    rl = lay[F_LAMBDA]
    rsw = lay[F_SUM_W]
    rnd = lay[F_N_DATA]
    ru = lay[F_U]
    rp = lay[F_P]
    rbeta = lay[F_BETA]
    rss = lay[F_SSS2]
    rsy = lay[F_SSYRES]
    rsx = lay[F_SSXRES]
    rsxy = lay[F_SXRESYRES]
    rsecv = lay[F_SUM_E_CV2]
    rs = lay[F_S]
    two_n = 2.0 * n
    xmz = wk[0:n]
    s_old = wk[n:2 * n]
    target = wk[2 * n:3 * n]
    e_cv = wk[3 * n:4 * n]
    z = wk[4 * n:5 * n]
    xres = wk[5 * n:5 * n + n * n]          # xres_r = z_r, the input residual before r
    dm_wk = wk[5 * n + n * n:]

    # §2.4 update_means: weighted, forgetting means of x and y (intercept beta0).
    swl = st[rsw, j] * st[rl, j]
    inv = 1.0 / (swl + w)
    rmx = lay[F_MEAN_X]
    rvx = lay[F_VAR_X]
    rb0 = lay[F_BETA0]
    for i in range(n):
        st[rmx + i, j] = (swl * st[rmx + i, j] + w * xn[i]) * inv
    beta0 = (swl * st[rb0, j] + w * yn) * inv
    st[rb0, j] = beta0
    for i in range(n):
        xmz[i] = xn[i] - st[rmx + i, j]
    ymz = yn - beta0
    for i in range(n):
        st[rvx + i, j] = (swl * st[rvx + i, j] + w * xmz[i] * xmz[i]) * inv

    # §2.4 update_regression (1): project with the current U, P: s_r = u_r^T z_r,
    # z_{r+1} = z_r - p_r s_r; (2) CV residuals with the current beta.
    for i in range(n):
        xres[i] = xmz[i]
    for r in range(n_reg):
        if r > 0:
            s_prev = s_old[r - 1]
            for i in range(n):
                xres[r * n + i] = xres[(r - 1) * n + i] - st[rp + (r - 1) * n + i, j] * s_prev
        s_old[r] = _dot(st, ru + r * n, j, xres[r * n:r * n + n], n)
    yhat = 0.0
    for r in range(n_reg):
        bs = st[rbeta + r, j] * s_old[r]
        yhat = bs if r == 0 else bs + yhat
        e_cv[r] = ymz - yhat
    target[0] = ymz                          # t_1 = ymz, t_{r+1} = e_cv_r
    for r in range(1, n_reg):
        target[r] = e_cv[r - 1]
    for r in range(n_reg):
        st[rsw + r, j] = st[rsw + r, j] * st[rl + r, j] + w
    ssp = 0.0
    for r in range(n_reg):
        lam = st[rl + r, j]
        ws = w * s_old[r]
        wt = w * target[r]
        ss2 = lam * st[rss + r, j] + s_old[r] * ws
        ssy = lam * st[rsy + r, j] + target[r] * ws
        st[rss + r, j] = ss2
        st[rsy + r, j] = ssy
        lam_slow = 0.1 * lam + 0.9          # only for U's statistics
        for i in range(n):
            x_ri = xres[r * n + i]
            st[rsx + r * n + i, j] = lam * st[rsx + r * n + i, j] + ws * x_ri
            st[rsxy + r * n + i, j] = lam_slow * st[rsxy + r * n + i, j] + wt * x_ri
        norm2 = st[rsxy + r * n, j] * st[rsxy + r * n, j]
        for i in range(1, n):
            norm2 += st[rsxy + r * n + i, j] * st[rsxy + r * n + i, j]
        if norm2 > 1e-24:
            inv_norm = 1.0 / math.sqrt(norm2)
            for i in range(n):
                st[ru + r * n + i, j] = st[rsxy + r * n + i, j] * inv_norm
        inv_s = 1.0 / ss2
        st[rbeta + r, j] = ssy * inv_s
        for i in range(n):
            st[rp + r * n + i, j] = st[rsx + r * n + i, j] * inv_s
        term = ws * ws * inv_s
        ssp = term if r == 0 else ssp + term
    rssp = lay[F_SSP]
    st[rssp, j] = st[rl + n_reg - 1, j] * st[rssp, j] + ssp

    # (3) re-project with the new U, P (stored in s) and predict; a young last projection
    # (n_data_R <= 2N) is not used.
    for i in range(n):
        z[i] = xmz[i]
    for r in range(n_reg):
        if r > 0:
            s_prev = st[rs + r - 1, j]
            for i in range(n):
                z[i] = z[i] - st[rp + (r - 1) * n + i, j] * s_prev
        st[rs + r, j] = _dot(st, ru + r * n, j, z, n)
    # part: sum over the first R - 1 directions (R >= 2), full: over all R.
    part = st[rbeta, j] * st[rs, j]
    for r in range(1, n_reg - 1):
        part = part + st[rbeta + r, j] * st[rs + r, j]
    full = part
    if n_reg > 1:
        full = part + st[rbeta + n_reg - 1, j] * st[rs + n_reg - 1, j]
    young = st[rnd + n_reg - 1, j] <= two_n
    if n_reg == 1:
        # The C code reads e_cv[-1] here (§2.11.7); the value is gated out: use ymz.
        ypred = 0.0 if young else full
        e_cv_used = ymz if young else e_cv[0]
    else:
        ypred = part if young else full
        e_cv_used = e_cv[n_reg - 2] if young else e_cv[n_reg - 1]
    e = ymz - ypred
    nd0 = st[rnd, j]
    lam0 = st[rl, j]
    gate = nd0 * (1.0 - lam0) > 0.1        # "enough data"; also derivOk[0] of §2.5
    if gate:
        rse2 = lay[F_SUM_E2]
        st[rse2, j] = st[rse2, j] * st[rl + n_reg - 1, j] + w * e * e
        for r in range(n_reg):
            st[rsecv + r, j] = st[rsecv + r, j] * st[rl + r, j] + w * e_cv[r] * e_cv[r]
    ypk = ypred + beta0
    if nd0 > two_n:
        st[lay[F_TRUST], j] = 1.0            # sticky

    if gate and par[P_UPDATE_D] != 0.0:
        _update_distance_metric(st, j, lay, par, n, n_reg, xn, w, dwdq, ddwdqdq, e_cv_used, e,
                                dm_wk)

    # §2.6 check_add_projection
    added = False
    if n_reg < n:
        nd_r = st[rnd + n_reg - 1, j]
        mse_r = st[rsecv + n_reg - 1, j] / st[rsw + n_reg - 1, j] + 1e-10
        mse_r1 = st[rsecv + n_reg - 2, j] / st[rsw + n_reg - 2, j] + 1e-10
        if (mse_r < par[P_ADD_THR] * mse_r1 and nd_r > 0.99 * nd0
                and nd_r * (1.0 - st[rl + n_reg - 1, j]) > 0.5):
            added = True
            st[rss + n_reg, j] = par[P_INIT_S2]
            st[ru + n_reg * n + n_reg, j] = 1.0
            st[rp + n_reg * n + n_reg, j] = 1.0
            st[rsw + n_reg, j] = INIT_SMALL
            st[lay[F_N_REG], j] = n_reg + 1
            st[rssp, j] = 0.0

    # §2.3: n_data_r = lambda_r n_data_r + 1, lambda_r = tau lambda_r + final (1 - tau)
    tau = par[P_TAU]
    lam_c = par[P_LAM_C]
    for r in range(n_reg):
        st[rnd + r, j] = st[rnd + r, j] * st[rl + r, j] + 1.0
        st[rl + r, j] = tau * st[rl + r, j] + lam_c
    if added:
        # A new projection starts with n_data = 0 (lwpr_mem_realloc_rf zeroes it).
        st[rnd + n_reg, j] = 1.0
        st[rl + n_reg, j] = tau * par[P_INIT_LAMBDA] + lam_c
    return ypk


@njit(**_KERNEL)
def _init_projections(st, j, lay, par, n, n_reg):
    """Projection statistics and IDBD log-rates of a new RF j (lwpr_aux_init_rf, §2.2)."""
    for i in range(n_reg):
        st[lay[F_U] + i * n + i, j] = 1.0
        st[lay[F_P] + i * n + i, j] = 1.0
        st[lay[F_SSS2] + i, j] = par[P_INIT_S2]
        st[lay[F_SUM_W] + i, j] = INIT_SMALL
        st[lay[F_N_DATA] + i, j] = INIT_SMALL
        st[lay[F_LAMBDA] + i, j] = par[P_INIT_LAMBDA]
    for a in range(n):
        for b in range(a, n):
            st[lay[F_B] + a * n + b, j] = math.log(st[lay[F_ALPHA] + a * n + b, j] + 1e-10)


@njit(**_KERNEL)
def _add_or_prune(st, counts, d, lay, par, n, n_rows, xn, yn, w_max, i_max, w_sec, i_sec):
    """
    Add an RF at xn if no activation exceeds w_gen, else maybe prune one (§2.7).

    A new RF copies D, M, alpha, beta0 and the number of projections of the most active RF
    when that one is trustworthy and w_max > 0.1 w_gen (C; MATLAB resets R to 2, §2.11.3).
    Pruning removes the RF with the *smaller* trace of D, the wider one (C; §2.11.1).
    """
    k = counts[0, d]
    sd = st[d]
    if w_max <= par[P_W_GEN]:
        for row in range(n_rows):
            sd[row, k] = 0.0
        nn = n * n
        if i_max >= 0 and w_max > 0.1 * par[P_W_GEN] and sd[lay[F_TRUST], i_max] > 0.0:
            for e_ab in range(nn):
                sd[lay[F_D] + e_ab, k] = sd[lay[F_D] + e_ab, i_max]
                sd[lay[F_M] + e_ab, k] = sd[lay[F_M] + e_ab, i_max]
                sd[lay[F_ALPHA] + e_ab, k] = sd[lay[F_ALPHA] + e_ab, i_max]
            sd[lay[F_BETA0], k] = sd[lay[F_BETA0], i_max]
            n_reg = int(sd[lay[F_N_REG], i_max])
        else:
            base = N_PARAMS + n + st.shape[0]
            for e_ab in range(nn):
                sd[lay[F_D] + e_ab, k] = par[base + e_ab]
                sd[lay[F_M] + e_ab, k] = par[base + nn + e_ab]
                sd[lay[F_ALPHA] + e_ab, k] = par[base + 2 * nn + e_ab]
            sd[lay[F_BETA0], k] = yn
            n_reg = 2 if n > 1 else 1
        sd[lay[F_N_REG], k] = n_reg
        _init_projections(sd, k, lay, par, n, n_reg)
        for i in range(n):
            sd[lay[F_C] + i, k] = xn[i]
        counts[0, d] = k + 1
        return
    if par[P_PRUNE_ON] == 0.0 or k < 2 or not w_sec > par[P_W_PRUNE]:
        return
    rd = lay[F_D]
    tr_max = sd[rd, i_max]
    tr_sec = sd[rd, i_sec]
    for i in range(1, n):
        tr_max += sd[rd + i * n + i, i_max]
        tr_sec += sd[rd + i * n + i, i_sec]
    prune = i_max if tr_max < tr_sec else i_sec
    for row in range(n_rows):
        if prune < k - 1:
            sd[row, prune] = sd[row, k - 1]
        sd[row, k - 1] = 0.0
    counts[0, d] = k - 1
    counts[1, d] += 1


@njit('int64(' + _ST + ', int64[:, ::1], float64[::1], float64[::1], int64[::1], float64[:], '
      'float64[:], float64[::1])', **_KERNEL)
def update(st, counts, stats, par, lay, x, y, out):
    """
    Learn one sample (x, y) in raw units; write the fit of every output into ``out`` (§2.3).

    Returns OK; NO_ROOM (nothing done: grow the capacity and call again) when an output has no
    free column for a new RF; FULL (done) when one has none left after this sample; BAD_X /
    BAD_Y (nothing changed) for a non-finite input.
    The fit is the reference's: the weighted yp_k of the trustworthy RFs *after* they absorbed
    the sample, 0 where none is trustworthy.  An RF whose update is not finite (an overflowing
    target, or 1 - h = 0 in §2.5) keeps its previous state and does not count (not in the
    reference, which carries inf/NaN on).
    """
    n = x.shape[0]
    n_out = y.shape[0]
    n_rows = st.shape[1]
    for i in range(n):
        if not math.isfinite(x[i]):
            return BAD_X
    for d in range(n_out):
        if not math.isfinite(y[d]):
            return BAD_Y
    for d in range(n_out):
        if counts[0, d] >= st.shape[2]:
            return NO_ROOM
    # Model statistics of the raw input (lwpr_aux_update_model_stats; informational, §2.11.10)
    nd = stats[0]
    stats[0] = nd + 1.0
    inv_n1 = 1.0 / stats[0]
    xn = np.empty(n)
    for i in range(n):
        m = (stats[1 + i] * nd + x[i]) * inv_n1
        stats[1 + i] = m
        aux = x[i] - m
        stats[1 + n + i] = (stats[1 + n + i] * nd + aux * aux) * inv_n1
        xn[i] = x[i] / par[N_PARAMS + i]
    gauss = par[P_GAUSS] != 0.0
    diag_q = par[P_DIAG_Q] != 0.0
    meta = par[P_META] != 0.0
    wk = np.empty(10 * n + 3 * n * n)
    dx = wk[0:n]
    rf_wk = wk[n:]
    backup = np.empty(n_rows)
    for d in range(n_out):
        sd = st[d]
        yn = y[d] / par[N_PARAMS + n + d]
        k = counts[0, d]
        w_max = 0.0
        i_max = -1
        w_sec = -1.0
        i_sec = -1
        num = 0.0
        den = 0.0
        for j in range(k):
            q = _activation(sd, j, lay, xn, n, diag_q, dx)
            w = _weight(q, gauss)
            # The two largest activations, first index on ties (argmax).
            if i_max < 0 or w > w_max:
                w_sec = w_max if i_max >= 0 else -1.0
                i_sec = i_max
                w_max = w
                i_max = j
            elif i_sec < 0 or w > w_sec:
                w_sec = w
                i_sec = j
            if not w > W_UPDATE:                 # hard-coded update gate (§2.10)
                continue
            if gauss:
                dwdq = w * -0.5
                ddwdqdq = 0.25 * w if meta else w
            else:
                dwdq = -0.5 * (1.0 - 0.25 * q)
                ddwdqdq = 0.125
            for row in range(n_rows):
                backup[row] = sd[row, j]
            ypk = _update_rf(sd, j, lay, par, n, xn, yn, w, dwdq, ddwdqdq, rf_wk)
            finite = math.isfinite(ypk)
            for row in range(n_rows):
                if not math.isfinite(sd[row, j]):
                    finite = False
                    break
            if not finite:
                for row in range(n_rows):
                    sd[row, j] = backup[row]
                continue
            if sd[lay[F_TRUST], j] > 0.0:
                num += w * ypk
                den += w
        out[d] = (num / den if den > 0.0 else 0.0) * par[N_PARAMS + n + d]
        if i_max < 0:
            w_max = 0.0
        _add_or_prune(st, counts, d, lay, par, n, n_rows, xn, yn, w_max, i_max, w_sec, i_sec)
    for d in range(n_out):
        if counts[0, d] >= st.shape[2]:
            return FULL
    return OK


@njit(**_KERNEL)
def _used_projections(sd, j, lay, n):
    """Return R' of RF j: R, or R - 1 while the last projection is young (§2.8)."""
    n_reg = int(sd[lay[F_N_REG], j])
    if sd[lay[F_N_DATA] + n_reg - 1, j] <= 2.0 * n:
        return n_reg - 1
    return n_reg


@njit(**_KERNEL)
def _local_prediction(sd, j, lay, n, n_eff, xn, z, s):
    """
    Return yp_k of RF j at xn through its projections, s_r written into ``s`` (§2.8).

    z = xn - mean_x (centred on mean_x, not c: §2.11.9); yp_k = beta0 + sum_r beta_r s_r.
    """
    rmx = lay[F_MEAN_X]
    for i in range(n):
        z[i] = xn[i] - sd[rmx + i, j]
    yk = sd[lay[F_BETA0], j]
    ru = lay[F_U]
    rp = lay[F_P]
    for r in range(n_eff):
        s_r = _dot(sd, ru + r * n, j, z, n)
        s[r] = s_r
        yk += s_r * sd[lay[F_BETA] + r, j]
        if r < n_eff - 1:
            for i in range(n):
                z[i] = z[i] - sd[rp + r * n + i, j] * s_r
    return yk


@njit('int64(' + _ST + ', int64[:, ::1], float64[::1], int64[::1], float64[:], float64, '
      'float64[::1], float64[::1])', **_KERNEL)
def predict(st, counts, par, lay, x, cutoff, out, conf):
    """
    Predict every output at the raw input x into ``out``, their confidence into ``conf``.

    The weighted mean of the local predictions of the trustworthy RFs with w > cutoff
    (lwpr_aux_predict_one_T / predict_conf_one_T, §2.8); 0 and confidence 1e20 where none
    contributes.  The confidence is computed only when ``conf`` has n_out elements.  Returns
    BAD_X for a non-finite x, else OK.
    """
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return BAD_X
    xn = np.empty(n)
    for i in range(n):
        xn[i] = x[i] / par[N_PARAMS + i]
    wk = np.empty(3 * n)
    dx = wk[0:n]
    z = wk[n:2 * n]
    s = wk[2 * n:3 * n]
    gauss = par[P_GAUSS] != 0.0
    diag_q = par[P_DIAG_Q] != 0.0
    with_conf = conf.shape[0] == out.shape[0]
    for d in range(out.shape[0]):
        sd = st[d]
        sw = 0.0
        swy = 0.0
        sw_sigma2 = 0.0
        swyy = 0.0
        for j in range(counts[0, d]):
            if sd[lay[F_TRUST], j] == 0.0:
                continue
            w = _weight(_activation(sd, j, lay, xn, n, diag_q, dx), gauss)
            if not w > cutoff:
                continue
            n_eff = _used_projections(sd, j, lay, n)
            yk = _local_prediction(sd, j, lay, n, n_eff, xn, z, s)
            sw += w
            swy += w * yk
            if with_conf:
                sig = 0.0
                for r in range(n_eff):
                    sig += s[r] * s[r] / sd[lay[F_SSS2] + r, j]
                last = n_eff - 1
                sigma2 = (sd[lay[F_SUM_E_CV2] + last, j]
                          / (sd[lay[F_SUM_W] + last, j] - sd[lay[F_SSP], j]) * (1.0 + w * sig))
                sw_sigma2 += w * sigma2
                swyy += w * yk * yk
        norm_out = par[N_PARAMS + n + d]
        if sw > 0.0:
            y = swy / sw
            out[d] = y * norm_out
            if with_conf:
                conf[d] = math.sqrt(abs(sw_sigma2 + swyy - swy * y)) / sw * norm_out
        else:
            out[d] = 0.0
            if with_conf:
                conf[d] = 1e20 * norm_out
    return OK


@njit(**_KERNEL)
def _slope(sd, j, lay, n, n_eff, a, slope):
    """
    Write the slope sum_r beta_r ds_r/dx of RF j into ``slope`` (shape (n,)).

    ds_r/dx = a_r with a_r = u_r - sum_{k<r} (u_r . p_k) a_k, lwpr_aux_compute_projection_d
    on row vectors, over the projections predict uses; ``a`` is scratch of n * n.
    """
    ru = lay[F_U]
    rp = lay[F_P]
    rbeta = lay[F_BETA]
    b0 = sd[rbeta, j] if n_eff > 0 else 0.0
    for i in range(n):
        a[i] = sd[ru + i, j]
        slope[i] = b0 * a[i]
    for r in range(1, n_eff):
        for i in range(n):
            a[r * n + i] = sd[ru + r * n + i, j]
        for k in range(r):
            up = sd[ru + r * n, j] * sd[rp + k * n, j]
            for i in range(1, n):
                up += sd[ru + r * n + i, j] * sd[rp + k * n + i, j]
            for i in range(n):
                a[r * n + i] -= up * a[k * n + i]
        b_r = sd[rbeta + r, j]
        for i in range(n):
            slope[i] = slope[i] + b_r * a[r * n + i]


@njit('int64(' + _ST + ', int64[:, ::1], float64[::1], int64[::1], float64[:], float64, '
      'float64[::1], float64[:, ::1])', **_KERNEL)
def predict_jacobian(st, counts, par, lay, x, cutoff, out, jac):
    """
    Predict every output at the raw input x into ``out`` and dy/dx into ``jac`` (n_out, n_in).

    The prediction is that of :func:`predict` (same arithmetic); the derivative, as
    lwpr_aux_predict_one_J_T, of sum_k w_k yp_k / sum_k w_k with yp_k's slope from
    :func:`_slope`, in raw units (norm_out / norm_in).  Returns BAD_X or OK.
    """
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return BAD_X
    xn = np.empty(n)
    for i in range(n):
        xn[i] = x[i] / par[N_PARAMS + i]
    wk = np.empty(8 * n + n * n)
    dx = wk[0:n]
    z = wk[n:2 * n]
    s = wk[2 * n:3 * n]
    slope = wk[3 * n:4 * n]
    sum_dwdx = wk[4 * n:5 * n]
    acc = wk[5 * n:6 * n]
    ddx = wk[6 * n:7 * n]
    acc_slope = wk[7 * n:8 * n]
    a = wk[8 * n:]
    gauss = par[P_GAUSS] != 0.0
    diag_q = par[P_DIAG_Q] != 0.0
    rd = lay[F_D]
    for d in range(out.shape[0]):
        sd = st[d]
        sw = 0.0
        swy = 0.0
        for i in range(n):
            sum_dwdx[i] = 0.0
            acc[i] = 0.0
            acc_slope[i] = 0.0
        for j in range(counts[0, d]):
            if sd[lay[F_TRUST], j] == 0.0:
                continue
            q = _activation(sd, j, lay, xn, n, diag_q, dx)
            w = _weight(q, gauss)
            if not w > cutoff:
                continue
            n_eff = _used_projections(sd, j, lay, n)
            yk = _local_prediction(sd, j, lay, n, n_eff, xn, z, s)
            sw += w
            swy += w * yk
            _slope(sd, j, lay, n, n_eff, a, slope)
            dwdq = -0.5 * w if gauss else -0.5 * (1.0 - 0.25 * q)
            for i in range(n):                     # (D dx)_i
                if diag_q:
                    ddx[i] = sd[rd + i * n + i, j] * dx[i]
                else:
                    ddx[i] = sd[rd + i, j] * dx[0]
                    for m in range(1, n):
                        ddx[i] += sd[rd + m * n + i, j] * dx[m]
            for i in range(n):
                dwdx = 2.0 * dwdq * ddx[i]
                sum_dwdx[i] += dwdx
                acc[i] += yk * dwdx
                acc_slope[i] += w * slope[i]
        norm_out = par[N_PARAMS + n + d]
        if sw > 0.0:
            y = swy / sw
            out[d] = y * norm_out
            for i in range(n):
                jac[d, i] = ((-y / sw * sum_dwdx[i] + (acc[i] + acc_slope[i]) / sw) * norm_out
                             / par[N_PARAMS + i])
        else:
            out[d] = 0.0
            for i in range(n):
                jac[d, i] = 0.0
    return OK


@njit('float64[:, ::1](' + _ST + ', int64[:, ::1], float64[::1], int64[::1])', **_KERNEL)
def linear_models(st, counts, par, lay):
    """
    Return one row per trustworthy RF of every output: [d, c (n), D (n*n), offset, slope (n)].

    The local linear model yp_k = offset + slope . xn of each RF (the reference's cached slope,
    §2.8), for :func:`predict_batch`.
    """
    n = (lay[F_MEAN_X] - lay[F_C])
    total = 0
    for d in range(st.shape[0]):
        for j in range(counts[0, d]):
            if st[d, lay[F_TRUST], j] != 0.0:
                total += 1
    width = 2 + 2 * n + n * n
    tab = np.empty((total, width))
    a = np.empty(n * n)
    slope = np.empty(n)
    row = 0
    for d in range(st.shape[0]):
        sd = st[d]
        for j in range(counts[0, d]):
            if sd[lay[F_TRUST], j] == 0.0:
                continue
            n_eff = _used_projections(sd, j, lay, n)
            _slope(sd, j, lay, n, n_eff, a, slope)
            off = sd[lay[F_MEAN_X], j] * slope[0]
            for i in range(1, n):
                off += sd[lay[F_MEAN_X] + i, j] * slope[i]
            tab[row, 0] = d
            for i in range(n):
                tab[row, 1 + i] = sd[lay[F_C] + i, j]
            for e_ab in range(n * n):
                tab[row, 1 + n + e_ab] = sd[lay[F_D] + e_ab, j]
            tab[row, 1 + n + n * n] = sd[lay[F_BETA0], j] - off
            for i in range(n):
                tab[row, 2 + n + n * n + i] = slope[i]
            row += 1
    return tab


@njit(**_KERNEL)
def _batch_row(tab, par, xq, cutoff, q_skip, n, out_row):
    """Predict one (normalised) query xq from the linear models ``tab`` into out_row."""
    n_out = out_row.shape[0]
    gauss = par[P_GAUSS] != 0.0
    diag_q = par[P_DIAG_Q] != 0.0
    for d in range(n_out):
        out_row[d] = 0.0
    d_cur = -1
    sw = 0.0
    swy = 0.0
    for k in range(tab.shape[0]):
        d = int(tab[k, 0])
        if d != d_cur:
            if d_cur >= 0 and sw > 0.0:
                out_row[d_cur] = swy / sw
            d_cur = d
            sw = 0.0
            swy = 0.0
        if diag_q:
            dx = xq[0] - tab[k, 1]
            q = tab[k, 1 + n] * dx * dx
            for i in range(1, n):
                dx = xq[i] - tab[k, 1 + i]
                q += tab[k, 1 + n + i * n + i] * dx * dx
        else:
            q = 0.0
            for jj in range(n):
                t = tab[k, 1 + n + jj] * (xq[0] - tab[k, 1])
                for i in range(1, n):
                    t += tab[k, 1 + n + i * n + jj] * (xq[i] - tab[k, 1 + i])
                q = (xq[jj] - tab[k, 1 + jj]) * t if jj == 0 else q + (xq[jj] - tab[k, 1 + jj]) * t
        if q > q_skip:                 # far outside: w <= cutoff for certain (no exp)
            continue
        w = _weight(q, gauss)
        if not w > cutoff:
            continue
        yk = tab[k, 1 + n + n * n]
        base = 2 + n + n * n
        for i in range(n):
            yk += tab[k, base + i] * xq[i]
        sw += w
        swy += w * yk
    if d_cur >= 0 and sw > 0.0:
        out_row[d_cur] = swy / sw
    for d in range(n_out):
        out_row[d] = out_row[d] * par[N_PARAMS + n + d]


@njit('void(float64[:, ::1], float64[::1], float64[:, ::1], float64, float64, '
      'float64[:, ::1])', **_KERNEL)
def predict_batch(tab, par, xn, cutoff, q_skip, out):
    """Predict the normalised queries xn (n_queries, n_in) into out (n_queries, n_out)."""
    n = xn.shape[1]
    for i in range(xn.shape[0]):
        _batch_row(tab, par, xn[i], cutoff, q_skip, n, out[i])


@njit('void(float64[:, ::1], float64[::1], float64[:, ::1], float64, float64, '
      'float64[:, ::1])', parallel=True, **_KERNEL)
def predict_batch_parallel(tab, par, xn, cutoff, q_skip, out):
    """:func:`predict_batch` with the queries split over numba's threads (prange)."""
    n = xn.shape[1]
    for i in prange(xn.shape[0]):
        _batch_row(tab, par, xn[i], cutoff, q_skip, n, out[i])
