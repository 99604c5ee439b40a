"""
Locally Weighted Projection Regression (LWPR), reference-exact and vectorised.

A numpy port of the algorithm of Vijayakumar, D'Souza and Schaal (2005) as the reference C
library (Klanke and Vijayakumar, version 1.2.6) computes it; see lwpr-reference.md §2.  Where
the library, its MATLAB version, its documentation and the paper disagree, this module follows
the C library (§2.11); every such place says so in a comment or docstring.

Design
------
Each output has an independent sub-model whose receptive fields (RFs) are stored *stacked*, one
column per RF, in a single field-major float64 array of shape (n_fields, capacity).  A field of
shape (a, b) occupies a*b consecutive rows, so every field of a block of RFs is a contiguous
(a, b, k) view.  ``update`` gathers the columns of the RFs whose activation exceeds 0.001 (the
reference's hard-coded update gate) with one ``take``, updates them all at once and scatters them
back with one assignment; ``predict`` evaluates all activations at once.  The only Python loops
are over the input dimension, the PLS projections and the outputs, never over RFs.

The arithmetic of every per-RF quantity is written in the association order of the C code, so
that for two inputs the model state follows the reference to the last bit or close to it (the
golden traces in test/data/lwpr_golden/ are reproduced over all 5000 steps: identical RF counts,
per-step predictions within 1e-14).  For three or more inputs the C dot product sums in a
different order (lwpr_math.c), so results agree to rounding only.

``predict`` and ``predict_J`` evaluate an RF through its local linear model
(offset + slope . x), cached per RF and rebuilt lazily after the RF was updated, as the
reference does once its ``slopeReady`` flag is set; this differs from the projection path by
rounding only.  ``predict_conf`` goes through the projections, as the reference does.

Cost: with a handful of active RFs the time is the number of numpy calls (~0.35 us each, ~1 us
when one operand is broadcast), not arithmetic.  The common case -- two inputs, diagonal D, no
meta-learning, RFs that pass derivOk (after ~100 updates with the default lambdas) -- has its
own update (``_update_block_2d``, about 110 calls) and, with several outputs, updates all
outputs' RFs as one block; it computes the same bits as the general path.  Measured on the
shared 2-core machine (CPU time, in the same run as the previous code): an update of the 2-D
cross model of bench/lwpr_bench.py (58 RFs, 7-8 of them active) ~117-133 us (was ~141-161 us),
far from the reference's 2.5 us; with two outputs (joint_learner's settings) ~143 us (was
~285 us); a prediction ~20 us; ``predict_batch`` uses matrix products and runs at about 1.7e6
queries/s or more.
"""

from __future__ import annotations

import io
import json
import math
import os
from typing import Any

import numpy as np
import numpy.typing as npt

from vsa_ros.core.atomic_file import write_bytes_atomically
from vsa_ros.core.npz_file import read_npz

__all__ = ['LWPR', 'FORMAT_NAME', 'FORMAT_VERSION']

FloatArray = npt.NDArray[np.float64]

#: Identifies files written by :meth:`LWPR.save` (stored inside the .npz).
FORMAT_NAME = 'vsa_ros.lwpr'
#: Version of the file layout; :meth:`LWPR.load` refuses any other version.
FORMAT_VERSION = 1

# Hard-coded constants of the reference (lwpr-reference.md §2.10).
_W_UPDATE = 0.001          # activation needed to update an RF
_INIT_SMALL = 1e-10        # initial sum_w and n_data of a projection
_GROW = 16                 # the reference grows its RF pointer arrays by 16

_add = np.add
_sub = np.subtract
_mul = np.multiply
_ADD = np.add.reduce
_MAX = np.maximum.reduce
_AND = np.logical_and.reduce
_OR = np.logical_or.reduce
_MIN = np.minimum.reduce
_FMAX = np.fmax.reduce
_div = np.divide


def _c(v: float) -> FloatArray:
    """
    Return v as a read-only 0-d array.

    A 0-d array operand takes numpy's fast same-type path; a Python float is converted on every
    call (about 0.2 us more per ufunc call on the hot paths).  The arithmetic is the same.
    """
    a = np.array(v, dtype=np.float64)
    a.flags.writeable = False
    return a


_ONE = _c(1.0)
_TWO = _c(2.0)
_M05 = _c(-0.5)
_P1 = _c(0.1)
_P9 = _c(0.9)
_EPS = _c(1e-10)

_NO_INDEX = np.zeros(0, dtype=np.intp)

_KERNELS = {'gaussian': 'Gaussian', 'bisquare': 'BiSquare'}

_DEFAULTS: dict[str, Any] = {
    'norm_in': 1.0,
    'norm_out': 1.0,
    'kernel': 'Gaussian',
    'diag_only': True,
    'update_D': True,
    'meta': False,
    'meta_rate': 250.0,
    'penalty': 1e-6,
    'init_alpha': 50.0,
    'init_D': 25.0,
    'w_gen': 0.1,
    'w_prune': 1.0,
    'init_lambda': 0.999,
    'final_lambda': 0.99999,
    'tau_lambda': 0.9999,
    'init_S2': 1e-10,
    'add_threshold': 0.5,
}

_SCALAR_PARAMS = ('meta_rate', 'penalty', 'w_gen', 'w_prune', 'init_lambda', 'final_lambda',
                  'tau_lambda', 'init_S2', 'add_threshold')
_BOOL_PARAMS = ('diag_only', 'update_D', 'meta')


def _layout(n_in: int) -> tuple[dict[str, tuple[int, int, tuple[int, ...]]], int]:
    """
    Return the row layout of the stacked RF state for ``n_in`` inputs.

    Returns a dict name -> (first row, end row, field shape) and the number of rows.  Projection
    fields are sized for the maximum number of PLS directions, R_max = n_in (§2.2).
    """
    n = n_in
    r = n_in
    shapes: list[tuple[str, tuple[int, ...]]] = [
        ('c', (n,)), ('mean_x', (n,)), ('beta0', ()), ('var_x', (n,)),
        ('D', (n, n)), ('M', (n, n)), ('alpha', (n, n)), ('b', (n, n)), ('h', (n, n)),
        # SSXres/SXresYres and SSs2/SSYres are adjacent: each pair is updated as one array.
        ('U', (r, n)), ('P', (r, n)), ('SSXres', (r, n)), ('SXresYres', (r, n)),
        ('beta', (r,)), ('SSs2', (r,)), ('SSYres', (r,)), ('H', (r,)), ('r', (r,)),
        ('sum_w', (r,)), ('sum_e_cv2', (r,)), ('n_data', (r,)), ('lambda', (r,)), ('s', (r,)),
        ('sum_e2', ()), ('SSp', ()), ('n_reg', ()), ('trustworthy', ()),
        # Caches of the local linear model (slope, offset), stale when dirty = 1.
        ('slope', (n,)), ('offset', ()), ('dirty', ()),
    ]
    out: dict[str, tuple[int, int, tuple[int, ...]]] = {}
    row = 0
    for name, shape in shapes:
        size = int(np.prod(shape)) if shape else 1
        out[name] = (row, row + size, shape)
        row += size
    return out, row


# Fields stored in files; 'slope', 'offset' and 'dirty' are caches derived from the others.
_SAVED_FIELDS = ('c', 'mean_x', 'var_x', 'D', 'M', 'alpha', 'b', 'h', 'U', 'P', 'SXresYres',
                 'SSXres', 'beta', 'SSs2', 'SSYres', 'H', 'r', 'sum_w', 'sum_e_cv2', 'n_data',
                 'lambda', 's', 'beta0', 'sum_e2', 'SSp', 'n_reg', 'trustworthy')


def _cholesky_upper(a: FloatArray) -> FloatArray | None:
    """
    Return upper-triangular M with a = M^T M, or None if ``a`` is not positive definite.

    Same recurrences as the reference's ``lwpr_math_cholesky`` (row by row), so a diagonal
    matrix gives exactly its element-wise square root.
    """
    n = a.shape[0]
    m = np.zeros_like(a)
    for k in range(n):
        for i in range(k):
            s = 0.0
            for j in range(i):
                s += m[j, i] * m[j, k]
            m[i, k] = (a[i, k] - s) / m[i, i]
        s = 0.0
        for j in range(k):
            s += m[j, k] * m[j, k]
        diag = a[k, k] - s
        if not diag > 0.0:
            return None
        m[k, k] = math.sqrt(diag)
    return m


class LWPR:
    """
    Incremental locally weighted projection regression, as the reference C library computes it.

    Parameters
    ----------
    n_in : int
        Input dimension N (>= 1).
    n_out : int
        Output dimension (>= 1); every output has its own, independent set of RFs (§2.9).
    **params
        Parameters with the reference's names and defaults (lwpr-reference.md §2.1):

        norm_in : float or array, shape (n_in,), default 1.0
            Inputs are divided element-wise by this before learning (no centering).
        norm_out : float or array, shape (n_out,), default 1.0
            Outputs are divided by this; predictions and confidences are scaled back.
        kernel : {'Gaussian', 'BiSquare'}, default 'Gaussian'
            BiSquare is w = (1 - q/4)^2 for q < 4, as the C code computes it (the Doxygen
            comment in lwpr.h says (1 - q/2)^2; §2.11.5).
        diag_only : bool, default True
            Learn only the diagonal of the distance metric.
        update_D : bool, default True
            Learn the distance metric.
        meta : bool, default False
            IDBD meta-learning of the learning rates.
        meta_rate : float, default 250
        penalty : float, default 1e-6
            Weight of the D regulariser (divided internally by n_in).
        init_alpha : float or array, shape (n_in, n_in), default 50
            Initial learning rates of M; a scalar fills every element (lwpr_set_init_alpha).
        init_D : float, array (n_in,) or array (n_in, n_in), default 25
            Initial distance metric: a scalar s means s*I, a vector its diagonal, a matrix must
            be symmetric positive definite.  With diag_only, give a diagonal matrix: the
            off-diagonal elements would enter the distance but are never learned (§2.9).
        w_gen : float, default 0.1
            Create an RF when no activation exceeds this.
        w_prune : float, default 1.0
            Prune when the second-highest activation exceeds this.  The code default 1.0 is
            used, not the 0.9 of lwpr_doc.tex (§2.11.2); with it pruning never fires.
        init_lambda, final_lambda, tau_lambda : float, defaults 0.999, 0.99999, 0.9999
            Forgetting-factor schedule.
        init_S2 : float, default 1e-10
        add_threshold : float, default 0.5
            Ratio test for adding a PLS direction.

    Notes
    -----
    Differences between the sources follow the C library (§2.11): the RF with the *smaller*
    trace of D (the wider one) is pruned; a template RF passes on its number of projections;
    the gate of a projection's derivative uses lambda of the first projection; while the last
    projection is young the error statistic E comes from the one before; only a positive step
    of M is limited; ``update`` returns the post-update fit of the trustworthy RFs only.

    One deliberate deviation: where the reference would store inf or NaN in an RF (an
    overflowing target, or 1 - h = 0 in the distance-metric step), that RF keeps its previous
    state for this sample instead.  On finite, well-scaled data this never triggers.

    """

    def __init__(self, n_in: int, n_out: int = 1, **params: Any) -> None:
        if isinstance(n_in, bool) or not isinstance(n_in, (int, np.integer)) or n_in < 1:
            raise ValueError(f'n_in must be a positive integer, got {n_in!r}')
        if isinstance(n_out, bool) or not isinstance(n_out, (int, np.integer)) or n_out < 1:
            raise ValueError(f'n_out must be a positive integer, got {n_out!r}')
        unknown = set(params) - set(_DEFAULTS)
        if unknown:
            raise TypeError(f'unknown LWPR parameter(s): {", ".join(sorted(unknown))}')
        self._n_in = int(n_in)
        self._n_out = int(n_out)
        merged = dict(_DEFAULTS)
        merged.update(params)
        self._set_params(merged)
        self._layout, self._n_rows = _layout(self._n_in)
        # Model-level statistics of the raw input (informational only, §2.11.10).
        self.n_data = 0
        self._mx = [0.0] * self._n_in
        self._vx = [0.0] * self._n_in
        self._state = [np.zeros((self._n_rows, _GROW)) for _ in range(self._n_out)]
        self._k = [0] * self._n_out
        self._n_pruned = [0] * self._n_out
        self._slope_cache: list[tuple[int, Any] | None] = [None] * n_out
        self._version = 0               # counts updates; invalidates the batch cache
        self._pred_version = -1         # _version at the last predict
        self._build_index()

    # ------------------------------------------------------------------ parameters

    def _set_params(self, p: dict[str, Any]) -> None:
        n, m = self._n_in, self._n_out
        for name in _SCALAR_PARAMS:
            v = p[name]
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f'{name} must be a real number, got {type(v).__name__}')
            v = float(v)
            if not math.isfinite(v):
                raise ValueError(f'{name} must be finite, got {v}')
            p[name] = v
        for name in _BOOL_PARAMS:
            v = p[name]
            if not isinstance(v, (bool, np.bool_, int, np.integer)) or int(v) not in (0, 1):
                raise TypeError(f'{name} must be a bool, got {v!r}')
            p[name] = bool(v)
        for name in ('meta_rate', 'init_S2'):
            if p[name] <= 0.0:
                raise ValueError(f'{name} must be > 0, got {p[name]}')
        if p['penalty'] < 0.0:
            raise ValueError(f'penalty must be >= 0, got {p["penalty"]}')
        if not 0.0 <= p['w_gen'] < 1.0:
            raise ValueError(f'w_gen must be in [0, 1), got {p["w_gen"]}')
        if p['w_prune'] <= 0.0:
            raise ValueError(f'w_prune must be > 0, got {p["w_prune"]}')
        for name in ('init_lambda', 'final_lambda', 'tau_lambda'):
            if not 0.0 < p[name] <= 1.0:
                raise ValueError(f'{name} must be in (0, 1], got {p[name]}')
        if p['add_threshold'] <= 0.0:
            raise ValueError(f'add_threshold must be > 0, got {p["add_threshold"]}')
        kernel = p['kernel']
        if not isinstance(kernel, str) or kernel.lower() not in _KERNELS:
            raise ValueError(f"kernel must be 'Gaussian' or 'BiSquare', got {kernel!r}")
        p['kernel'] = _KERNELS[kernel.lower()]

        p['norm_in'] = self._positive_vector(p['norm_in'], n, 'norm_in')
        p['norm_out'] = self._positive_vector(p['norm_out'], m, 'norm_out')

        alpha = np.array(p['init_alpha'], dtype=float)
        if alpha.ndim == 0:
            alpha = np.full((n, n), float(alpha))
        if alpha.shape != (n, n):
            raise ValueError(f'init_alpha must be a scalar or of shape ({n}, {n}), '
                             f'got shape {alpha.shape}')
        if not np.all(np.isfinite(alpha)) or np.any(alpha <= 0.0):
            raise ValueError('init_alpha must be finite and > 0 in every element')
        p['init_alpha'] = alpha

        d = np.array(p['init_D'], dtype=float)
        if not np.all(np.isfinite(d)):
            raise ValueError('init_D must be finite')
        if d.ndim == 0:
            if d <= 0.0:
                raise ValueError(f'init_D must be > 0, got {float(d)}')
            d_mat = float(d) * np.eye(n)
            m_mat = math.sqrt(float(d)) * np.eye(n)     # lwpr_set_init_D_spherical
        elif d.ndim == 1:
            if d.shape != (n,) or np.any(d <= 0.0):
                raise ValueError(f'init_D as a vector must have shape ({n},) and be > 0')
            d_mat = np.diag(d)
            m_mat = np.diag(np.sqrt(d))                 # lwpr_set_init_D_diagonal
        else:
            if d.shape != (n, n):
                raise ValueError(f'init_D must be of shape ({n}, {n}), got {d.shape}')
            if not np.array_equal(d, d.T):
                raise ValueError('init_D must be symmetric')
            chol = _cholesky_upper(d)                   # lwpr_set_init_D
            if chol is None:
                raise ValueError('init_D must be positive definite')
            d_mat, m_mat = d.copy(), chol
        p['init_D'] = d_mat
        p['init_M'] = m_mat
        self._p = p
        self._diag_q = bool(p['diag_only']) and bool(np.all(d_mat == np.diag(np.diag(d_mat))))

    @staticmethod
    def _positive_vector(v: Any, size: int, name: str) -> FloatArray:
        a = np.array(v, dtype=float)
        if a.ndim == 0:
            a = np.full(size, float(a))
        if a.shape != (size,):
            raise ValueError(f'{name} must be a scalar or of shape ({size},), got {a.shape}')
        if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
            raise ValueError(f'{name} must be finite and > 0')
        return a

    @property
    def n_in(self) -> int:
        """Input dimension."""
        return self._n_in

    @property
    def n_out(self) -> int:
        """Output dimension."""
        return self._n_out

    @property
    def params(self) -> dict[str, Any]:
        """Copy of the parameters (reference names; arrays where the reference has them)."""
        out = {}
        for k, v in self._p.items():
            out[k] = v.copy() if isinstance(v, np.ndarray) else v
        return out

    def __getattr__(self, name: str) -> Any:
        # Parameters read as attributes (model.w_gen, model.init_D, ...); read-only, because a
        # change must go through the validation of the constructor.
        p = self.__dict__.get('_p')
        if p is not None and name in p:
            v = p[name]
            return v.copy() if isinstance(v, np.ndarray) else v
        raise AttributeError(name)

    @property
    def mean_x(self) -> FloatArray:
        """Return the running mean of the raw inputs seen by update, shape (n_in,)."""
        return np.array(self._mx)

    @property
    def var_x(self) -> FloatArray:
        """Return the running variance of the raw inputs seen by update, shape (n_in,)."""
        return np.array(self._vx)

    @property
    def num_rfs(self) -> list[int]:
        """Return the number of receptive fields, one count per output."""
        return list(self._k)

    @property
    def n_pruned(self) -> list[int]:
        """Return the number of pruned receptive fields, one count per output."""
        return list(self._n_pruned)

    # ------------------------------------------------------------------ state helpers

    def _build_index(self) -> None:
        """Precompute the constants the hot paths use (avoids per-call work)."""
        lay = self._layout
        n = self._n_in
        self._sl = {k: slice(a, b) for k, (a, b, _) in lay.items()}
        self._row = {k: a for k, (a, b, _) in lay.items()}
        a_d = lay['D'][0]
        a_m = lay['M'][0]
        a_al = lay['alpha'][0]
        a_b = lay['b'][0]
        a_h = lay['h'][0]
        step = n + 1
        # Rows of the diagonal elements of the N x N fields.
        self._sl_Dd = slice(a_d, a_d + n * n, step)
        self._sl_Md = slice(a_m, a_m + n * n, step)
        self._sl_ad = slice(a_al, a_al + n * n, step)
        self._sl_bd = slice(a_b, a_b + n * n, step)
        self._sl_hd = slice(a_h, a_h + n * n, step)
        self._triu = np.triu(np.ones((n, n), dtype=bool))[:, :, None]
        self._triu_f = self._triu.astype(float)
        p = self._p
        self._two_n = 2.0 * n
        self._pen2 = p['penalty'] / n + p['penalty'] / n   # C doubles the penalty (§2.5)
        self._lam_c = p['final_lambda'] * (1.0 - p['tau_lambda'])
        self._gauss = p['kernel'] == 'Gaussian'
        self._r_index = np.arange(n)[:, None]
        self._xy = np.empty((n + 1, 1))
        row = self._row
        self._rs = {}
        for R in range(1, n + 1):
            self._rs[R] = tuple(slice(row[f], row[f] + R) for f in (
                'lambda', 'sum_w', 'n_data', 's', 'beta', 'sum_e_cv2', 'H', 'r')) + tuple(
                slice(row[f], row[f] + R * n) for f in ('U', 'P')) + (
                slice(row['SSs2'], row['SSs2'] + 2 * n),
                slice(row['SSXres'], row['SSXres'] + 2 * n * n))
        self._s_mb = slice(row['mean_x'], row['mean_x'] + n + 1)
        self._s_var = self._sl['var_x']
        self._s_c = self._sl['c']
        self._r_nreg = row['n_reg']
        self._r_trust = row['trustworthy']
        self._r_ssp = row['SSp']
        self._r_se2 = row['sum_e2']
        self._r_dirty = row['dirty']
        self._s_so = slice(row['slope'], row['slope'] + n + 1)   # slope rows, then offset
        self._norm_in = p['norm_in']
        self._norm_out = p['norm_out']
        self._w_gen = p['w_gen']
        self._update_D = p['update_D']
        self._meta = p['meta']
        self._diag_only = p['diag_only']
        self._tau = p['tau_lambda']
        # With n_in <= 2 every RF has R = n_in from its creation and never adds a projection.
        self._fixed_r = n <= 2
        # Both kernels have w <= 1, so w_sec > w_prune >= 1 never happens (§2.1).
        self._prune_on = p['w_prune'] < 1.0
        self._coef = []
        for m in range(n):
            cm = np.ones((1, n, 1))
            cm[0, m, 0] = 2.0
            self._coef.append(cm)
        # The common case gets a specialised update (_update_block_2d): two inputs (so every
        # RF has R = 2 projections), diagonal distance metric, no meta-learning.
        self._fast2 = n == 2 and self._diag_only and not self._meta
        # mean_x, beta0 and var_x are adjacent rows (one multiplication scales all three).
        self._s_mbv = slice(row['mean_x'], row['var_x'] + n)
        self._pen2_c = _c(self._pen2)
        self._two_n_c = _c(self._two_n)
        self._tau_c = _c(self._tau)
        self._lam_c_c = _c(self._lam_c)
        # Template of a fresh RF column (everything the C code sets to a non-zero value).
        self._fresh = self._fresh_column()

    def _fresh_column(self) -> FloatArray:
        """Column of a new RF without template (lwpr_aux_init_rf with RFT == NULL)."""
        p = self._p
        n = self._n_in
        col = np.zeros(self._n_rows)
        lay = self._layout
        n_reg = 2 if n > 1 else 1
        col[self._sl['D']] = p['init_D'].ravel()
        col[self._sl['M']] = p['init_M'].ravel()
        col[self._sl['alpha']] = p['init_alpha'].ravel()
        self._init_projection_rows(col, n_reg)
        col[lay['n_reg'][0]] = n_reg
        return col

    def _init_projection_rows(self, col: FloatArray, n_reg: int) -> None:
        """Set the projection statistics and IDBD log-rates of a new RF column (§2.2)."""
        n = self._n_in
        p = self._p
        u = col[self._sl['U']].reshape(n, n)
        pp = col[self._sl['P']].reshape(n, n)
        for i in range(n_reg):
            u[i, i] = 1.0
            pp[i, i] = 1.0
        col[self._row['SSs2']:self._row['SSs2'] + n_reg] = p['init_S2']
        col[self._row['sum_w']:self._row['sum_w'] + n_reg] = _INIT_SMALL
        col[self._row['n_data']:self._row['n_data'] + n_reg] = _INIT_SMALL
        col[self._row['lambda']:self._row['lambda'] + n_reg] = p['init_lambda']
        alpha = col[self._sl['alpha']].reshape(n, n)
        b = col[self._sl['b']].reshape(n, n)
        b[...] = np.where(self._triu[:, :, 0], np.log(alpha + 1e-10), 0.0)

    def _grow(self, d: int) -> None:
        st = self._state[d]
        new = np.zeros((self._n_rows, st.shape[1] + _GROW))
        new[:, :st.shape[1]] = st
        self._state[d] = new

    # ------------------------------------------------------------------ input checks

    def _check_x(self, x: Any) -> FloatArray:
        a = np.asarray(x, dtype=float)
        if a.shape != (self._n_in,):
            if a.size == self._n_in and a.ndim <= 2 and (a.ndim == 0 or 1 in a.shape):
                a = a.reshape(self._n_in)
            else:
                raise ValueError(f'x must have shape ({self._n_in},), got {a.shape}')
        if not _AND(np.isfinite(a)):
            raise ValueError('x must be finite (no NaN or infinity)')
        return a

    def _check_y(self, y: Any) -> FloatArray:
        a = np.asarray(y, dtype=float)
        if a.shape != (self._n_out,):
            if a.size == self._n_out and a.ndim <= 2 and (a.ndim == 0 or 1 in a.shape):
                a = a.reshape(self._n_out)
            else:
                raise ValueError(f'y must have shape ({self._n_out},), got {a.shape}')
        if not _AND(np.isfinite(a)):
            raise ValueError('y must be finite (no NaN or infinity)')
        return a

    @staticmethod
    def _check_cutoff(cutoff: Any) -> float:
        c = float(cutoff)
        if not math.isfinite(c) or c < 0.0:
            raise ValueError(f'cutoff must be finite and >= 0, got {cutoff!r}')
        return c

    # ------------------------------------------------------------------ activations

    def _activations(self, st: FloatArray, k: int, xn: FloatArray) -> tuple[FloatArray,
                                                                            FloatArray]:
        """
        Return (w, q) of the first k RFs of a sub-model at the normalised input xn (N, 1).

        q = dx^T D dx with dx = xn - c, summed as in lwpr_aux_update_one_T.
        """
        dx = _sub(xn, st[self._s_c, :k])
        if self._diag_q:
            t = _mul(st[self._sl_Dd, :k], dx)
            _mul(t, dx, t)
            # Two rows: one addition is the sum over axis 0 and cheaper than a reduction.
            q = _add(t[0], t[1]) if self._n_in == 2 else _ADD(t, 0)
        else:
            n = self._n_in
            dmat = st[self._sl['D'], :k].reshape(n, n, k)
            dxd = (dmat * dx[:, None, :]).sum(0)        # column j of D dotted with dx
            q = (dx * dxd).sum(0)
        return q, dx

    def _kernel(self, q: FloatArray) -> FloatArray:
        if self._gauss:
            return np.exp(_mul(q, _M05))
        t = 1.0 - 0.25 * q
        np.maximum(t, 0.0, out=t)
        return t * t

    # ------------------------------------------------------------------ update

    def update(self, x: npt.ArrayLike, y: npt.ArrayLike) -> FloatArray:
        """
        Learn one sample and return the model's fit at x after learning it.

        Parameters
        ----------
        x : array_like, shape (n_in,)
            Input (raw units; divided by norm_in internally).
        y : array_like, shape (n_out,)
            Target (a scalar is accepted when n_out == 1).

        Returns
        -------
        ndarray, shape (n_out,)
            As the reference's ``lwpr_update``: the weighted fit of the trustworthy RFs *after*
            they absorbed the sample (not a held-out prediction; §2.3), 0 where none is
            trustworthy.

        Raises
        ------
        ValueError
            If x or y has the wrong shape or is not finite; the model is then unchanged.

        """
        x = self._check_x(x)
        y = self._check_y(y)
        # Model statistics of the raw input (lwpr_aux_update_model_stats).
        nd = float(self.n_data)
        self.n_data += 1
        inv_n1 = 1.0 / float(self.n_data)
        mx = self._mx
        vx = self._vx
        for i, xi in enumerate(x.tolist()):       # N Python floats: cheaper than numpy here
            mx[i] = m = (mx[i] * nd + xi) * inv_n1
            aux = xi - m
            vx[i] = (vx[i] * nd + aux * aux) * inv_n1
        xy = self._xy
        n = self._n_in
        np.divide(x, self._norm_in, out=xy[:n, 0])
        yn = y / self._norm_out
        out = np.empty(self._n_out)
        if self._fast2 and self._n_out > 1:
            self._update_outputs_2d(xy, yn, out)
        else:
            for d in range(self._n_out):
                xy[n, 0] = yn[d]
                out[d] = self._update_one(d, xy, float(yn[d]))
        out *= self._norm_out
        self._version += 1
        return out

    def _update_one(self, d: int, xy: FloatArray, yn: float) -> float:
        """One output's part of lwpr_update (lwpr_aux_update_one_T and add_prune)."""
        sel = self._select(d, xy[:self._n_in])
        yp = self._learn(d, xy, sel) if sel[3].size else 0.0
        if sel[2] <= self._w_gen or self._prune_on:
            self._add_prune(d, xy[:self._n_in], yn, sel[2], sel[1], sel[0])
        return yp

    def _select(self, d: int, xn: FloatArray) -> tuple[Any, ...]:
        """
        Return the activations of output d's RFs at xn and the RFs to update.

        A tuple (w, i_max, w_max, idx, w[idx], dw/dq[idx], d2w/dq2[idx]); w is None and idx
        empty when there is no RF yet.
        """
        st = self._state[d]
        k = self._k[d]
        if k == 0:
            return None, -1, 0.0, _NO_INDEX, None, None, None
        q = self._activations(st, k, xn)[0]
        if self._gauss:
            w = np.exp(_mul(q, _M05, q), out=q)      # q is not needed any more
        else:
            t = 1.0 - 0.25 * q
            np.maximum(t, 0.0, out=t)
            w = t * t
        i_max = int(w.argmax())
        w_max = float(w[i_max])
        idx = (w > _W_UPDATE).nonzero()[0]
        if not idx.size:
            return w, i_max, w_max, idx, None, None, None
        wa = w[idx]
        if self._gauss:
            dwdq = _mul(wa, _M05)
            ddwdqdq = 0.25 * wa if self._meta else wa    # unused without meta
        else:
            dwdq = -0.5 * t[idx]
            ddwdqdq = np.full(idx.size, 0.125)
        return w, i_max, w_max, idx, wa, dwdq, ddwdqdq

    def _learn(self, d: int, xy: FloatArray, sel: tuple[Any, ...],
               block: FloatArray | None = None, settled: bool | None = None) -> float:
        """
        Update output d's RFs selected by :meth:`_select`; return the fit at x (§2.3).

        ``block`` and ``settled`` may pass in the gathered block and its :meth:`_settled`
        (two inputs only, where all RFs form one group).
        """
        st = self._state[d]
        idx, wa, dwdq, ddwdqdq = sel[3:]
        if self._fixed_r:
            groups = [(self._n_in, idx, wa, dwdq, ddwdqdq)]
        else:
            nreg = st[self._r_nreg, idx]
            groups = []
            for rr in np.unique(nreg):
                m = nreg == rr
                groups.append((int(rr), idx[m], wa[m], dwdq[m], ddwdqdq[m]))
        num = 0.0
        den = 0.0
        for n_reg, gidx, gw, gdw, gddw in groups:
            if block is None:
                block = st.take(gidx, axis=1)
            with np.errstate(all='ignore'):
                if self._fast2 and (self._settled(block) if settled is None else settled):
                    ypk = self._update_block_2d(block, xy, gw, gdw)
                else:
                    ypk = self._update_block(block, n_reg, xy, gw, gdw, gddw)
                # An inf or NaN anywhere makes the sum non-finite: one call instead of
                # isfinite and two reductions in the common, all-finite case.
                all_finite = math.isfinite(_ADD(block, None))
            part_num, part_den = self._store(st, gidx, gw, block, ypk, all_finite)
            num += part_num
            den += part_den
            block = None
        return num / den if den > 0.0 else 0.0

    def _store(self, st: FloatArray, gidx: FloatArray, gw: FloatArray, block: FloatArray,
               ypk: FloatArray, all_finite: bool) -> tuple[float, float]:
        """
        Write an updated block back; return sum w yp_k and sum w over its trustworthy RFs.

        ``all_finite`` False means "maybe not": the block is then tested column by column.
        """
        if not all_finite:
            finite = _AND(np.isfinite(block), 0)
            all_finite = bool(_AND(finite))       # the sum may just have overflowed
        # trustworthy is 0/1, so this sums w * yp_k over the trustworthy RFs.
        wt = gw * block[self._r_trust]
        if all_finite:
            st[:, gidx] = block
        else:
            # Guard (not in the reference, which would carry the inf/NaN on): an RF whose
            # update overflowed or divided by zero (1 - h = 0 in §2.5) keeps its previous
            # state and does not count towards the fit.
            st[:, gidx[finite]] = block[:, finite]
            wt = wt * finite
            ypk = np.where(finite, ypk, 0.0)
        return float(_ADD(wt * ypk)), float(_ADD(wt))

    def _update_outputs_2d(self, xy: FloatArray, yn: FloatArray, out: FloatArray) -> None:
        """
        Update every output of a model with the :meth:`_update_block_2d` case at once.

        The outputs' sub-models are independent, and so are the columns of a block, so when
        the RFs to update of every output are settled they are updated as one block (their
        columns side by side, the target row of xy per column): the numbers are those of one
        output after the other, for half (with two outputs) of the numpy calls.  Writes the
        fits, in normalised units, into ``out``.
        """
        n = self._n_in
        xn = xy[:n]
        sels = [self._select(d, xn) for d in range(self._n_out)]
        active = [d for d in range(self._n_out) if sels[d][3].size]
        blocks = [self._state[d].take(sels[d][3], axis=1) for d in active]
        settled = [self._settled(b) for b in blocks]
        out[:] = 0.0
        if len(active) > 1 and all(settled):
            g = np.concatenate(blocks, axis=1)
            xyc = np.empty((n + 1, g.shape[1]))
            xyc[:n] = xn
            a = 0
            for d, b in zip(active, blocks):
                xyc[n, a:a + b.shape[1]] = yn[d]
                a += b.shape[1]
            w = np.concatenate([sels[d][4] for d in active])
            dwdq = np.concatenate([sels[d][5] for d in active])
            with np.errstate(all='ignore'):
                ypk = self._update_block_2d(g, xyc, w, dwdq)
                all_finite = math.isfinite(_ADD(g, None))
            a = 0
            for d, b in zip(active, blocks):
                e = a + b.shape[1]
                sel = sels[d]
                num, den = self._store(self._state[d], sel[3], sel[4], g[:, a:e], ypk[a:e],
                                       all_finite)
                # 0.0 + num as in _learn, so that a fit of -0.0 comes out the same.
                out[d] = (0.0 + num) / (0.0 + den) if 0.0 + den > 0.0 else 0.0
                a = e
        else:
            for d, b, s in zip(active, blocks, settled):
                xy[n, 0] = yn[d]
                out[d] = self._learn(d, xy, sels[d], b, s)
        for d in range(self._n_out):
            sel = sels[d]
            if sel[2] <= self._w_gen or self._prune_on:
                self._add_prune(d, xn, float(yn[d]), sel[2], sel[1], sel[0])

    def _settled(self, g: FloatArray) -> bool:
        """
        Return whether every RF of block g passes derivOk[0] and has no young projection.

        These are the tests update_regression and update_distance_metric make per RF (the
        same expressions, so the same decisions); when they hold for the whole block,
        :meth:`_update_block_2d` can drop its masks.
        """
        r_nd = self._row['n_data']
        gate = _mul(g[r_nd], _sub(_ONE, g[self._row['lambda']]))
        # minimum.reduce propagates NaN, so a NaN fails both tests as it fails the comparison.
        return bool(_MIN(gate) > 0.1) and bool(_MIN(g[r_nd + 1]) > self._two_n)

    def _update_block_2d(self, g: FloatArray, xy: FloatArray, w: FloatArray,
                         dwdq: FloatArray) -> FloatArray:
        """
        Update a settled block of RFs of a two-input model with diagonal D and no meta.

        The same arithmetic as :meth:`_update_block` and :meth:`_update_dm` for n_in = R = 2,
        diag_only and meta off, when :meth:`_settled` holds (derivOk of every projection, no
        young last projection), which is all but the first few hundred updates of an RF.
        Every expression keeps the C code's association order, so the state and yp_k are
        bit-for-bit those of the general path; what differs is the number of numpy calls
        (sums of two rows as one addition instead of a reduction, constants as 0-d arrays, no
        masks, the mean/variance scaling as one multiplication).  Returns yp_k, shape (k,).
        """
        kk = g.shape[1]
        (s_lam, s_sw, s_nd, s_s, s_beta, s_secv, s_H, s_r, s_U, s_P, s_ss, s_sx) = self._rs[2]
        lam = g[s_lam]
        sum_w = g[s_sw]
        n_data = g[s_nd]
        lam0 = lam[0]
        lam1 = lam[1]
        # A ufunc call that broadcasts costs about three times one on equal shapes, so xy, w,
        # 1 / (swl + w) and lambda are repeated once into the shapes they meet below.
        sc = np.empty((14, kk))
        xyk = sc[0:3]                           # xy for every RF
        xyk[...] = xy
        w4 = sc[3:7]
        w4[...] = w
        inv3 = sc[7:10]
        dwdq2 = sc[10:12]
        dwdq2[...] = dwdq
        dj2 = sc[12:14]

        # --- update_means (§2.4): [mean_x; beta0] with xy = [xn; yn], then var_x
        swl = _mul(sum_w[0], lam0)
        inv = _add(swl, w, inv3[0])
        _div(_ONE, inv, inv)
        inv3[1:] = inv
        mbv = g[self._s_mbv]                    # rows mean_x (2), beta0, var_x (2)
        sm = _mul(swl, mbv)
        mb = mbv[:3]
        t = sm[:3]
        _add(t, _mul(w4[0:3], xyk), t)
        _mul(t, inv3, mb)
        # buf rows: s (2) | ymz | e_cv (2) | e, so buf[:4] = [s; ytarget], buf[3:] = [e_cv; e];
        # xres = [xmz; xres_1], the residuals of the input before each projection.
        buf = np.empty((6, kk))
        xres = np.empty((2, 2, kk))
        xmz = _sub(xyk[:2], mb[:2], xres[0])
        ymz = _sub(xyk[2], mb[2], buf[2])
        t = _mul(w4[0:2], xmz)
        _mul(t, xmz, t)
        _add(sm[3:], t, t)
        _mul(t, inv3[0:2], mbv[3:])

        # --- update_regression (§2.4), step (1) with the current U, P.
        U = g[s_U]                              # rows u_0 (2), u_1 (2)
        P = g[s_P]
        t = _mul(U[0:2], xmz)
        s0 = _add(t[0], t[1], buf[0])
        _sub(xmz, _mul(P[0:2], s0), xres[1])
        t = _mul(U[2:4], xres[1])
        _add(t[0], t[1], buf[1])
        beta = g[s_beta]
        bs = _mul(beta, buf[0:2])
        _sub(ymz, bs[0], buf[3])
        _sub(ymz, _add(bs[1], bs[0]), buf[4])
        e_cv = buf[3:5]
        _add(_mul(sum_w, lam), w4[0:2], sum_w)
        wsv = _mul(w4, buf[0:4])                # [w s; w ytarget]
        wsj = wsv[0:2]
        # lams = [lambda; lambda; lambda_slow] with lambda_slow = 0.9 + 0.1 lambda for U
        lams = np.empty((3, 2, kk))
        lams[0:2] = lam
        _add(_mul(lam, _P1, lams[2]), _P9, lams[2])
        lam2 = lams[0:2]
        # [SSs2; SSYres] = lambda [SSs2; SSYres] + [s; ytarget] w s
        ss = g[s_ss].reshape(2, 2, kk)
        _add(_mul(lam2, ss), _mul(buf[0:4].reshape(2, 2, kk), wsj), ss)
        # [SSXres; SXresYres] = [lambda; lambda_slow] [..] + [w s; w ytarget] xres
        lm = lams[1:3]
        sx = g[s_sx].reshape(2, 2, 2, kk)
        _add(_mul(lm[:, :, None, :], sx), _mul(wsv.reshape(2, 2, 1, kk), xres), sx)
        sxy = sx[1]
        t = _mul(sxy, sxy)
        unorm = _add(t[:, 0], t[:, 1])
        U3 = U.reshape(2, 2, kk)
        if _MIN(unorm, None) > 1e-24:
            t = np.sqrt(unorm)
            _mul(sxy, _div(_ONE, t, t)[:, None, :], U3)
        else:
            ok_u = unorm > 1e-24
            safe = np.where(ok_u, unorm, 1.0)
            U3[...] = np.where(ok_u[:, None, :], sxy * (1.0 / np.sqrt(safe))[:, None, :], U3)
        inv_s = _div(_ONE, ss[0])
        _mul(ss[1], inv_s, beta)
        _mul(sx[0], inv_s[:, None, :], P.reshape(2, 2, kk))
        ssp = g[self._r_ssp]
        t = _mul(wsj, wsj)
        _mul(t, inv_s, t)
        _add(_mul(lam1, ssp), _add(t[0], t[1]), ssp)

        # step (3): re-project with the new U, P; no projection is young (settled block).
        s = g[s_s]
        t = _mul(U[0:2], xmz)
        _add(t[0], t[1], s[0])
        z = _sub(xmz, _mul(P[0:2], s[0]))
        t = _mul(U[2:4], z)
        _add(t[0], t[1], s[1])
        bs = _mul(beta, s)
        ypred = _add(bs[0], bs[1])
        e = _sub(ymz, ypred, buf[5])
        se2 = g[self._r_se2]
        secv = g[s_secv]
        ee = buf[3:6]
        t = _mul(w4[0:3], ee)                   # [w e_cv^2; w e^2]
        _mul(t, ee, t)
        _add(_mul(se2, lam1), t[2], se2)
        _add(_mul(secv, lam), t[0:2], secv)
        ypk = _add(ypred, mb[2])
        tr = g[self._r_trust]
        if _MIN(n_data[0]) > self._two_n:
            np.maximum(tr, _ONE, out=tr)        # what the mask does where it is all true
        else:
            np.maximum(tr, n_data[0] > self._two_n, out=tr)

        # --- update_distance_metric (§2.5): derivOk holds for every projection.
        if self._update_D:
            SSs2 = ss[0]
            Hr = g[s_H.start:s_r.stop].reshape(2, 2, kk)     # [H; r], adjacent rows
            ecv = e_cv[1]                       # e_cv of the last projection
            ecv2 = _mul(ecv, ecv)
            sq = _mul(s, s)
            _div(sq, SSs2, sq)
            pp = np.empty((2, 2, kk))               # [Pse; Ps]
            Ps = _div(s, SSs2, pp[1])
            h = _add(sq[0], sq[1])
            _mul(h, w, h)
            W = sum_w[0]
            E = secv[1]                         # n_data of the last projection > 2N
            T = _add(E, _EPS)
            _div(se2, T, T)
            _mul(T, T, T)
            _mul(T, T, T)
            np.minimum(T, _ONE, out=T)
            T4 = np.empty((2, 2, kk))
            T4[...] = T
            _mul(e, Ps, pp[0])
            # terms = 2 Pse H + 2 Ps Ps r, each product in the C order
            t = _mul(_TWO, pp)
            _mul(t[1], Ps, t[1])
            _mul(t, Hr, t)
            terms = _add(t[0], t[1])
            t = np.negative(E)
            _div(t, W, t)
            dj1 = _add(t, ecv2)
            _sub(dj1, terms[0], dj1)
            _sub(dj1, terms[1], dj1)
            _div(dj1, W, dj1)
            dj2[...] = dj1
            wW = _div(w, W)
            dx = _sub(xyk[:2], g[self._s_c])
            Md = g[self._sl_Md]
            Dd = g[self._sl_Dd]
            ad = g[self._sl_ad]
            aux = _mul(_TWO, Md)
            dqdM = _mul(dx, dx)
            _mul(dqdM, aux, dqdM)
            dJdM = _mul(self._pen2_c, Dd)
            _mul(dJdM, aux, dJdM)
            _mul(wW, dJdM, dJdM)
            _add(dJdM, _mul(_mul(dqdM, dwdq2, dqdM), dj2), dJdM)  # dwdM = dqdM dwdq
            am = np.abs(Md)
            maxM = np.maximum(am[0], am[1])
            delta = _mul(ad, T4[0])
            _mul(delta, dJdM, delta)
            lim = np.greater(delta, _mul(_P1, maxM))
            if _OR(lim, None):
                ad[...] = np.where(lim, ad * 0.5, ad)
                Md[...] = np.where(lim, Md, Md - delta)
            else:
                _sub(Md, delta, Md)
            _mul(Md, Md, Dd)
            # Memory terms of the LOO gradient, [H; r] as one stack:
            # H = lam H + (w / omh) s e_cv T,  r = lam r + (w w e_cv^2 / omh) s s T.
            omh = _sub(_ONE, h)
            a = np.empty((2, 1, kk))
            _div(w, omh, a[0, 0])
            t = _mul(w, w, a[1, 0])
            _mul(t, ecv2, t)
            _div(t, omh, t)
            t = _mul(a, s)
            _mul(t[0], ecv, t[0])
            _mul(t[1], s, t[1])
            _mul(t, T4, t)
            _add(_mul(lam2, Hr), t, Hr)

        # --- n_data and lambda (§2.3); R = n_in: no projection to add (§2.6)
        _add(_mul(n_data, lam), _ONE, n_data)
        _add(_mul(self._tau_c, lam), self._lam_c_c, lam)
        g[self._r_dirty] = 1.0
        return ypk

    def _update_block(self, g: FloatArray, R: int, xy: FloatArray, w: FloatArray,
                      dwdq: FloatArray, ddwdqdq: FloatArray) -> FloatArray:
        """
        Update the RFs of a gathered block g (n_rows, k) that all have R projections.

        Implements update_means, update_regression, update_distance_metric,
        check_add_projection and the n_data/lambda step of lwpr_aux_update_one_T (§2.3-2.6),
        with every expression in the C code's association order.  Results are written with
        the ufuncs' ``out`` argument and statistics with the same recursion are updated as one
        stacked array, because with a handful of RFs the cost is the number of numpy calls.
        Returns the per-RF fits yp_k, shape (k,).
        """
        n = self._n_in
        kk = g.shape[1]
        (s_lam, s_sw, s_nd, s_s, s_beta, s_secv, s_H, s_r, s_U, s_P, s_ss, s_sx) = self._rs[R]
        two_n = self._two_n
        lam = g[s_lam]
        sum_w = g[s_sw]
        n_data = g[s_nd]
        nd0 = n_data[0]                    # views: n_data and lambda change only at the end
        ndR = n_data[R - 1]
        lam0 = lam[0]

        # --- update_means (§2.4); mean_x and beta0 are adjacent rows, xy = [xn; yn]
        swl = sum_w[0] * lam0
        inv = 1.0 / (swl + w)
        mb = g[self._s_mb]
        _mul(_add(swl * mb, w * xy), inv, mb)
        dmz = xy - mb
        xmz = dmz[:n]
        ymz = dmz[n]
        var_x = g[self._s_var]
        _mul(_add(swl * var_x, w * xmz * xmz), inv, var_x)

        # --- update_regression (§2.4), step (1): project with the current U, P.
        # buf rows: s (R) | ymz | e_cv (R), so buf[:2R] = [s; ytarget], buf[R+1:] = e_cv.
        U = g[s_U].reshape(R, n, kk)
        P = g[s_P].reshape(R, n, kk)
        buf = np.empty((2 * R + 1, kk))
        xres = np.empty((R, n, kk))
        xres[0] = xmz
        _ADD(U[0] * xmz, 0, None, buf[0])
        for r in range(1, R):
            _sub(xres[r - 1], P[r - 1] * buf[r - 1], xres[r])
            _ADD(U[r] * xres[r], 0, None, buf[r])
        beta = g[s_beta]
        bs = beta * buf[:R]
        buf[R] = ymz
        acc = bs[0]
        _sub(ymz, acc, buf[R + 1])
        for r in range(1, R):
            acc = bs[r] + acc
            _sub(ymz, acc, buf[R + 1 + r])
        e_cv = buf[R + 1:]
        sv = buf[:2 * R].reshape(2, R, kk)          # [s; ytarget]
        _add(sum_w * lam, w, sum_w)
        wsv = w * sv                                # [w s; w ytarget]
        wsj = wsv[0]
        # [SSs2; SSYres] = lambda [SSs2; SSYres] + [s; ytarget] w s
        ss = g[s_ss].reshape(2, -1, kk)[:, :R]
        _add(lam * ss, sv * wsj, ss)
        # [SSXres; SXresYres] = [lambda; lambda_slow] [..] + [w s; w ytarget] xres, with
        # lambda_slow = 0.9 + 0.1 lambda for U's statistics.
        lm = np.empty((2, R, kk))
        lm[0] = lam
        _add(0.1 * lam, 0.9, lm[1])
        sx = g[s_sx].reshape(2, -1, n, kk)[:, :R]
        _add(lm[:, :, None, :] * sx, wsv[:, :, None, :] * xres, sx)
        sxy = sx[1]
        unorm = _ADD(sxy * sxy, 1)
        ok_u = unorm > 1e-24
        if _AND(ok_u.ravel()):
            _mul(sxy, (1.0 / np.sqrt(unorm))[:, None, :], U)
        else:
            safe = np.where(ok_u, unorm, 1.0)
            U[...] = np.where(ok_u[:, None, :], sxy * (1.0 / np.sqrt(safe))[:, None, :], U)
        ss2 = ss[0]
        inv_s = 1.0 / ss2
        _mul(ss[1], inv_s, beta)
        _mul(sx[0], inv_s[:, None, :], P)
        ssp = g[self._r_ssp]
        _add(lam[R - 1] * ssp, _ADD(wsj * wsj * inv_s, 0), ssp)

        # step (3): re-project with the new U, P
        s = g[s_s]
        _ADD(U[0] * xmz, 0, None, s[0])
        z = xmz
        for r in range(1, R):
            z = z - P[r - 1] * s[r - 1]
            _ADD(U[r] * z, 0, None, s[r])
        bs = beta * s
        part = bs[0]                       # sum over the first R - 1 directions (R >= 2)
        for r in range(1, R - 1):
            part = part + bs[r]
        full = part + bs[R - 1] if R > 1 else part
        young = ndR <= two_n
        if _OR(young):
            if R == 1:
                # The C code reads e_cv[-1] here (§2.11.7); the value is gated out: use ymz.
                ypred = np.where(young, 0.0, full)
                ecv_r = np.where(young, ymz, e_cv[0])
            else:
                ypred = np.where(young, part, full)
                ecv_r = np.where(young, e_cv[R - 2], e_cv[R - 1])
        else:
            ypred = full
            ecv_r = e_cv[R - 1]
        e = ymz - ypred
        gate = nd0 * (1.0 - lam0) > 0.1    # also derivOk[0] of the distance metric
        se2 = g[self._r_se2]
        secv = g[s_secv]
        all_gate = _AND(gate)
        if all_gate:
            _add(se2 * lam[R - 1], w * e * e, se2)
            _add(secv * lam, w * e_cv * e_cv, secv)
        elif _OR(gate):
            se2[...] = np.where(gate, se2 * lam[R - 1] + w * e * e, se2)
            secv[...] = np.where(gate, secv * lam + w * e_cv * e_cv, secv)
        ypk = ypred + mb[n]
        tr = g[self._r_trust]
        np.maximum(tr, nd0 > two_n, out=tr)

        # --- update_distance_metric (§2.5)
        if self._update_D:
            if all_gate:
                self._update_dm(g, R, xy, w, dwdq, ddwdqdq, ecv_r, e)
            elif _OR(gate):
                sub = g[:, gate]
                self._update_dm(sub, R, xy, w[gate], dwdq[gate], ddwdqdq[gate],
                                ecv_r[gate], e[gate])
                g[:, gate] = sub

        # --- check_add_projection (§2.6)
        added = None
        if R < n:
            p = self._p
            sw_ = g[s_sw]
            mse_r = secv[R - 1] / sw_[R - 1] + 1e-10
            mse_r1 = secv[R - 2] / sw_[R - 2] + 1e-10
            added = ((mse_r < p['add_threshold'] * mse_r1) & (ndR > 0.99 * nd0)
                     & (ndR * (1.0 - lam[R - 1]) > 0.5))
            if _OR(added):
                row = self._row
                g[row['SSs2'] + R, added] = p['init_S2']
                g[row['U'] + R * n + R, added] = 1.0
                g[row['P'] + R * n + R, added] = 1.0
                g[row['sum_w'] + R, added] = _INIT_SMALL
                g[self._r_nreg, added] = R + 1
                g[self._r_ssp, added] = 0.0
            else:
                added = None

        # --- n_data and lambda (§2.3), for every projection incl. one just added
        _add(n_data * lam, 1.0, n_data)
        _add(self._tau * lam, self._lam_c, lam)
        if added is not None:
            # A new projection starts with n_data = 0 (lwpr_mem_realloc_rf zeroes it).
            row = self._row
            g[row['n_data'] + R, added] = 1.0
            g[row['lambda'] + R, added] = self._tau * self._p['init_lambda'] + self._lam_c
        g[self._r_dirty] = 1.0
        return ypk

    def _update_dm(self, g: FloatArray, R: int, xy: FloatArray, w: FloatArray,
                   dwdq: FloatArray, ddwdqdq: FloatArray, e_cv: FloatArray,
                   e: FloatArray) -> None:
        """
        Distance-metric learning of a block whose RFs all pass derivOk[0] (§2.5).

        Follows lwpr_aux_update_distance_metric and lwpr_aux_dist_derivatives; derivOk of
        every projection uses lambda of the first (C; MATLAB uses lambda_r, §2.11.4).
        """
        n = self._n_in
        kk = g.shape[1]
        (s_lam, s_sw, s_nd, s_s, s_beta, s_secv, s_H, s_r, s_U, s_P, s_ss, s_sx) = self._rs[R]
        meta = self._meta
        s = g[s_s]
        SSs2 = g[s_ss][:R]
        lam = g[s_lam]
        H = g[s_H]
        rr = g[s_r]
        secv = g[s_secv]

        if self._fixed_r:
            # All projections of an RF were created together, so their n_data are equal and
            # derivOk of every projection equals derivOk[0], which holds for this block.
            ok = None
        else:
            n_data = g[s_nd]
            ok = n_data * (1.0 - lam[0]) > 0.1
            if _AND(ok.ravel()):
                ok = None
        ecv2 = e_cv * e_cv
        ss = s * s / SSs2
        Ps = s / SSs2
        if ok is not None:
            ss = ss * ok
            Ps = Ps * ok
        h = _ADD(ss, 0) * w
        W = g[s_sw.start]
        if R == 1:
            E = secv[0]
        else:
            big = g[s_nd.start + R - 1] > self._two_n
            E = secv[R - 1] if _AND(big) else np.where(big, secv[R - 1], secv[R - 2])
        T = g[self._r_se2] / (E + 1e-10)
        _mul(T, T, T)
        _mul(T, T, T)
        np.minimum(T, 1.0, out=T)
        Pse = e * Ps
        terms = 2.0 * Pse * H + 2.0 * Ps * Ps * rr
        dj1 = -E / W + ecv2
        for r in range(R):
            dj1 = dj1 - terms[r]
        dj1 = dj1 / W
        wW = w / W
        pen2 = self._pen2
        dx = xy[:n] - g[self._s_c]

        if meta:
            e2 = e * e
            sPse = _ADD(s * Pse, 0)
            ddj1 = 2.0 * (e2 * h / w - ecv2 / W) + E / (W * W)
            t4 = 4.0 * (Pse / W + Ps * sPse) * H
            for r in range(R):
                ddj1 = ddj1 + t4[r]
            ddj1 = ddj1 / W

        if self._diag_only:
            Md = g[self._sl_Md]
            Dd = g[self._sl_Dd]
            ad = g[self._sl_ad]
            aux = 2.0 * Md
            dqdM = dx * dx * aux
            dwdM = dqdM * dwdq
            dJdM = wW * (pen2 * Dd * aux) + dwdM * dj1
            maxM = _MAX(np.abs(Md), 0)
            if meta:
                bd = g[self._sl_bd]
                hd = g[self._sl_hd]
                ddwdMdM = ddwdqdq * dqdM * dqdM + 2.0 * dwdq * dx * dx
                ddJ2 = pen2 * (2.0 * Dd + aux * aux)
                ddJdMdM = wW * ddJ2 + ddwdMdM * dj1 + dwdM * dwdM * ddj1
                self._idbd(bd, ad, hd, dJdM, ddJdMdM, T)
            delta = ad * T * dJdM
            lim = delta > 0.1 * maxM
            if _OR(lim.ravel()):
                ad[...] = np.where(lim, ad * 0.5, ad)
                Md[...] = np.where(lim, Md, Md - delta)
            else:
                _sub(Md, delta, Md)
            _mul(Md, Md, Dd)
        else:
            M = g[self._sl['M']].reshape(n, n, kk)
            D = g[self._sl['D']].reshape(n, n, kk)
            A = g[self._sl['alpha']].reshape(n, n, kk)
            mdx = _ADD(M * dx[None, :, :], 1)                   # (M dx)_n
            md = _ADD(M[:, :, None, :] * D[None, :, :, :], 1)   # (M D)_nm
            dqdM = mdx[:, None, :] * (2.0 * dx)[None, :, :]
            dwdM = dqdM * dwdq
            dJdM = (wW * ((2.0 * pen2) * md) + dwdM * dj1) * self._triu_f
            maxM = _MAX(np.abs(M).reshape(n * n, kk), 0)
            if meta:
                Bm = g[self._sl['b']].reshape(n, n, kk)
                Hm = g[self._sl['h']].reshape(n, n, kk)
                ddwdMdM = ddwdqdq * dqdM * dqdM + (2.0 * dwdq * dx * dx)[None, :, :]
                msq = M * M
                aux1 = np.empty((n, n, kk))
                for m in range(n):
                    _ADD(msq * self._coef[m], 1, None, aux1[:, m])
                ddiag = g[self._sl_Dd]                          # (n, k): D_mm
                ddJ2 = (2.0 * pen2) * (ddiag[None, :, :] + aux1)
                ddJdMdM = wW * ddJ2 + ddwdMdM * dj1 + dwdM * dwdM * ddj1
                b_new, a_new, h_new = Bm.copy(), A.copy(), Hm.copy()
                self._idbd(b_new, a_new, h_new, dJdM, ddJdMdM, T)
                tri = self._triu
                Bm[...] = np.where(tri, b_new, Bm)
                A[...] = np.where(tri, a_new, A)
                Hm[...] = np.where(tri, h_new, Hm)
            delta = A * T * dJdM
            lim = delta > 0.1 * maxM
            if _OR(lim.ravel()):
                A[...] = np.where(lim, A * 0.5, A)
                M[...] = np.where(lim, M, M - delta)
            else:
                _sub(M, delta, M)
            _ADD(M[:, :, None, :] * M[:, None, :, :], 0, None, D)

        # Memory terms of the LOO gradient, for the projections that pass derivOk.
        omh = 1.0 - h
        if ok is None:
            _add(lam * H, (w / omh) * s * e_cv * T, H)
            _add(lam * rr, (w * w * ecv2 / omh) * s * s * T, rr)
        else:
            H[...] = np.where(ok, lam * H + (w / omh) * s * e_cv * T, H)
            rr[...] = np.where(ok, lam * rr + (w * w * ecv2 / omh) * s * s * T, rr)

    def _idbd(self, b: FloatArray, alpha: FloatArray, hm: FloatArray, dJdM: FloatArray,
              ddJdMdM: FloatArray, T: FloatArray) -> None:
        """Incremental delta-bar-delta (Sutton 1992) with the reference's clips (§2.5)."""
        aux = self._p['meta_rate'] * T * dJdM * hm
        np.clip(aux, -0.1, 0.1, out=aux)
        bn = b - aux
        np.clip(bn, -10.0, 10.0, out=bn)
        b[...] = bn
        an = np.exp(bn)
        alpha[...] = an
        aux = 1.0 - an * ddJdMdM * T
        np.maximum(aux, 0.0, out=aux)
        hm[...] = hm * aux - an * T * dJdM

    def _add_prune(self, d: int, xn: FloatArray, yn: float, w_max: float, i_max: int,
                   w: FloatArray | None) -> None:
        """Add an RF or prune one (lwpr_aux_update_one_add_prune, §2.7)."""
        p = self._p
        st = self._state[d]
        k = self._k[d]
        if w_max <= p['w_gen']:
            if k == st.shape[1]:
                self._grow(d)
                st = self._state[d]
            col = st[:, k]
            row = self._row
            if w_max > 0.1 * p['w_gen'] and st[row['trustworthy'], i_max] > 0.0:
                # Template: D, M, alpha, beta0 and the number of projections (C; MATLAB
                # resets it to 2, §2.11.3).
                col[...] = 0.0
                for name in ('D', 'M', 'alpha'):
                    col[self._sl[name]] = st[self._sl[name], i_max]
                col[row['beta0']] = st[row['beta0'], i_max]
                n_reg = int(st[row['n_reg'], i_max])
                col[row['n_reg']] = n_reg
                self._init_projection_rows(col, n_reg)
            else:
                col[...] = self._fresh
                col[row['beta0']] = yn
            col[self._sl['c']] = xn[:, 0]
            col[self._r_dirty] = 1.0
            self._k[d] = k + 1
            return
        if w is None or k < 2 or p['w_prune'] >= 1.0:
            # Both kernels have w <= 1, so w_sec > w_prune >= 1 cannot happen.
            return
        w2 = w.copy()
        w2[i_max] = -1.0
        i_sec = int(w2.argmax())
        if not w2[i_sec] > p['w_prune']:
            return
        tr_max = st[self._sl_Dd, i_max].sum()
        tr_sec = st[self._sl_Dd, i_sec].sum()
        # C prunes the RF with the smaller trace of D, i.e. the wider one; MATLAB the
        # narrower (§2.11.1).  The last RF moves into the freed column.
        prune = i_max if tr_max < tr_sec else i_sec
        if prune < k - 1:
            st[:, prune] = st[:, k - 1]
        st[:, k - 1] = 0.0
        self._k[d] = k - 1
        self._n_pruned[d] += 1

    # ------------------------------------------------------------------ prediction

    def _predict_one(self, d: int, xn: FloatArray, cutoff: float, conf: bool,
                     jac: bool) -> tuple[float, float, FloatArray | None]:
        """
        Prediction of output d at xn (N, 1); optionally confidence and dy/dxn (§2.8).

        The Jacobian, and the plain prediction when the cached local models of the RFs it
        needs are fresh, use each RF's local linear model through its cached slope, as the
        reference does once ``slopeReady`` is set (lwpr_aux_predict_one_T).  Otherwise (right
        after an update, the control-loop pattern) the first prediction goes through the PLS
        projections, which is cheaper than rebuilding the slopes, and a second prediction
        without an update in between rebuilds them; the confidence always uses the projections.
        """
        k = self._k[d]
        st = self._state[d]
        n = self._n_in
        if k == 0:
            return 0.0, 1e20, (np.zeros(n) if jac else None)
        q, dx = self._activations(st, k, xn)
        w = self._kernel(q)
        idx = ((w > cutoff) & (st[self._r_trust, :k] > 0.0)).nonzero()[0]
        if idx.size == 0:
            return 0.0, 1e20, (np.zeros(n) if jac else None)
        ws = w[idx]
        sw = _ADD(ws)
        if jac or self._pred_version == self._version:
            slopes = not conf
        elif conf:
            slopes = False
        else:
            # Right after an update: the slopes only if none of these RFs changed.
            slopes = not _OR(st[self._r_dirty].take(idx) > 0.0)
        if slopes:
            if jac or self._pred_version == self._version:     # else every cache is fresh
                self._ensure_slopes(st, idx)
            so = st[self._s_so].take(idx, axis=1)           # rows: slope (n), offset
            slope = so[:n]
            t = _mul(slope, xn)
            yk = so[n] + (_add(t[0], t[1]) if n == 2 else _ADD(t, 0))
            swy = _ADD(ws * yk)
            y = float(swy / sw)
            if not jac:
                return y, 0.0, None
            dxs = dx[:, idx]
            if self._diag_q:
                ddx = st[self._sl_Dd].take(idx, axis=1) * dxs
            else:
                dmat = st[self._sl['D']].take(idx, axis=1).reshape(n, n, idx.size)
                ddx = _ADD(dmat * dxs[:, None, :], 0)
            if self._gauss:
                dwdq = -0.5 * ws
            else:
                dwdq = -0.5 * (1.0 - 0.25 * q[idx])
            dwdx = 2.0 * dwdq * ddx                              # (n, kk)
            sum_dwdx = _ADD(dwdx, 1)
            acc = _ADD(yk * dwdx, 1) + _ADD(ws * slope, 1)
            return y, 0.0, -y / sw * sum_dwdx + acc / sw
        g = st.take(idx, axis=1)
        if not conf and n == 2 and self._all_projections_used(g):
            return self._predict_projections_2d(g, xn, ws, sw), 0.0, None
        kk = idx.size
        row = self._row
        z = xn - g[self._sl['mean_x']]
        U = g[self._sl['U']].reshape(n, n, kk)
        P = g[self._sl['P']].reshape(n, n, kk)
        n_eff, bp = self._used_projections(g)
        r_max = int(_MAX(n_eff))
        yk = g[row['beta0']].copy()
        s_list = []
        for r in range(r_max):
            sr = _ADD(U[r] * z, 0)
            s_list.append(sr)
            yk += sr * bp[r]
            if r < r_max - 1:
                z = z - P[r] * sr
        swy = _ADD(ws * yk)
        y = float(swy / sw)
        if not conf:
            return y, 0.0, None
        SSs2 = g[row['SSs2']:row['SSs2'] + n]
        sig = np.zeros(kk)
        for r in range(r_max):
            use = r < n_eff
            sig += np.where(use, s_list[r] * s_list[r] / np.where(use, SSs2[r], 1.0), 0.0)
        last = (n_eff - 1).astype(int)[None, :]
        secv = np.take_along_axis(g[row['sum_e_cv2']:row['sum_e_cv2'] + n], last, 0)[0]
        sumw = np.take_along_axis(g[row['sum_w']:row['sum_w'] + n], last, 0)[0]
        sigma2 = secv / (sumw - g[self._r_ssp]) * (1.0 + ws * sig)
        val = float(_ADD(ws * sigma2)) + float(_ADD(ws * yk * yk)) - float(swy) * y
        return y, math.sqrt(abs(val)) / float(sw), None

    def _all_projections_used(self, g: FloatArray) -> bool:
        """Return whether every RF of block g has R = n_in = 2 and no young projection."""
        return (bool(_MIN(g[self._row['n_data'] + 1]) > self._two_n)
                and bool(_MIN(g[self._r_nreg]) >= 2.0))

    def _predict_projections_2d(self, g: FloatArray, xn: FloatArray, ws: FloatArray,
                                sw: FloatArray) -> float:
        """
        Return the prediction through the projections of a two-input block using both.

        The projection path of :meth:`_predict_one` for n_in = 2 when
        :meth:`_all_projections_used` holds (then beta' = beta), with the same arithmetic in
        the same order and the sums over the two inputs as one addition.
        """
        U = g[self._sl['U']]                    # rows u_0 (2), u_1 (2)
        P = g[self._sl['P']]
        beta = g[self._sl['beta']]
        z = _sub(xn, g[self._sl['mean_x']])
        t = _mul(U[0:2], z)
        s0 = _add(t[0], t[1])
        yk = _add(g[self._row['beta0']], _mul(s0, beta[0]))
        z = _sub(z, _mul(P[0:2], s0))
        t = _mul(U[2:4], z)
        _add(yk, _mul(_add(t[0], t[1]), beta[1]), yk)
        return float(_ADD(_mul(ws, yk)) / sw)

    def _ensure_slopes(self, st: FloatArray, idx: FloatArray) -> None:
        """Recompute the cached local linear models of the RFs in idx that changed."""
        dirty = st[self._r_dirty].take(idx)
        # fmax ignores NaN as the comparison does: "none > 0" in one call, the common case.
        if not idx.size or not _FMAX(dirty) > 0.0:
            return
        stale = idx[dirty > 0.0]
        g = st.take(stale, axis=1)
        slope = self._slopes(g, stale.size)
        off = g[self._row['beta0']] - _ADD(slope * g[self._sl['mean_x']], 0)
        n = self._n_in
        so = np.empty((n + 1, stale.size))
        so[:n] = slope
        so[n] = off
        st[self._s_so, stale] = so
        st[self._r_dirty, stale] = 0.0

    def _used_projections(self, g: FloatArray) -> tuple[FloatArray, FloatArray]:
        """
        Return (R', beta') of a block: projections used by predict and their betas.

        R' = R - 1 while the last projection is young (n_data_R <= 2N), else R; beta' has the
        unused directions zeroed (lwpr_aux_predict_one_T, §2.8).
        """
        n = self._n_in
        kk = g.shape[1]
        n_reg = g[self._r_nreg]
        r_nd = self._row['n_data']
        if self._fixed_r:
            nd_last = g[r_nd + n - 1]
        else:
            nd_last = g[r_nd:r_nd + n].T[np.arange(kk), n_reg.astype(int) - 1]
        n_eff = n_reg - (nd_last <= self._two_n)
        r_b = self._row['beta']
        bp = g[r_b:r_b + n] * (self._r_index < n_eff)
        return n_eff, bp

    def _slopes(self, g: FloatArray, kk: int) -> FloatArray:
        """
        Return the slopes sum_r beta_r ds_r/dx of a block, shape (n, kk).

        ds_r/dx = a_r with a_r = u_r - sum_{j<r} (u_r . p_j) a_j, which is the recursion of
        lwpr_aux_compute_projection_d written on row vectors, over the projections predict
        uses (the young last one left out).
        """
        n = self._n_in
        U = g[self._sl['U']].reshape(n, n, kk)
        P = g[self._sl['P']].reshape(n, n, kk)
        n_eff, bp = self._used_projections(g)
        r_max = int(_MAX(n_eff))
        a_list: list[FloatArray] = []
        slope = bp[0] * U[0]
        a_list.append(U[0])
        for r in range(1, r_max):
            a = U[r].copy()
            for j in range(r):
                a -= _ADD(U[r] * P[j], 0) * a_list[j]
            a_list.append(a)
            slope = slope + bp[r] * a
        return slope

    def _xn_from(self, x: Any) -> FloatArray:
        x = self._check_x(x)
        return (x / self._norm_in)[:, None]

    def predict(self, x: npt.ArrayLike, cutoff: float = 0.001) -> FloatArray:
        """
        Predict the outputs at x.

        Parameters
        ----------
        x : array_like, shape (n_in,)
            Query input.
        cutoff : float, default 0.001
            RFs with activation <= cutoff are ignored (the C examples use 0.001, the old
            Python binding 0).

        Returns
        -------
        ndarray, shape (n_out,)
            Weighted mean of the trustworthy RFs' local linear predictions, 0 where none
            contributes.

        """
        xn = self._xn_from(x)
        c = self._check_cutoff(cutoff)
        if self._n_out == 1:
            out = np.array([self._predict_one(0, xn, c, False, False)[0]])
        else:
            out = np.empty(self._n_out)
            for d in range(self._n_out):
                out[d] = self._predict_one(d, xn, c, False, False)[0]
        self._pred_version = self._version
        return out * self._norm_out

    def predict_conf(self, x: npt.ArrayLike,
                     cutoff: float = 0.001) -> tuple[FloatArray, FloatArray]:
        """
        Predict the outputs at x and their confidence (§2.8).

        Parameters
        ----------
        x : array_like, shape (n_in,)
            Query input.
        cutoff : float, default 0.001
            RFs with activation <= cutoff are ignored.

        Returns
        -------
        y : ndarray, shape (n_out,)
            Prediction, computed through the PLS projections as lwpr_aux_predict_conf_one_T.
        conf : ndarray, shape (n_out,)
            A predictive standard deviation including the noise (not a 95 % bound); 1e20 where
            no RF contributes.

        """
        xn = self._xn_from(x)
        c = self._check_cutoff(cutoff)
        y = np.empty(self._n_out)
        conf = np.empty(self._n_out)
        for d in range(self._n_out):
            y[d], conf[d], _ = self._predict_one(d, xn, c, True, False)
        return y * self._norm_out, conf * self._norm_out

    def predict_J(self, x: npt.ArrayLike,
                  cutoff: float = 0.001) -> tuple[FloatArray, FloatArray]:
        """
        Predict the outputs at x and the Jacobian dy/dx of the prediction (§2.8).

        Parameters
        ----------
        x : array_like, shape (n_in,)
            Query input.
        cutoff : float, default 0.001
            RFs with activation <= cutoff are ignored (their activation's derivative too, as
            in lwpr_aux_predict_one_J_T).

        Returns
        -------
        y : ndarray, shape (n_out,)
            Prediction (the value of :meth:`predict`, to rounding).
        J : ndarray, shape (n_out, n_in)
            Derivative of the prediction with respect to the raw input (includes the
            norm_out / norm_in scaling).

        """
        xn = self._xn_from(x)
        c = self._check_cutoff(cutoff)
        y = np.empty(self._n_out)
        jac = np.empty((self._n_out, self._n_in))
        for d in range(self._n_out):
            y[d], _, jv = self._predict_one(d, xn, c, False, True)
            jac[d] = jv
        no = self._norm_out
        return y * no, jac * no[:, None] / self._norm_in[None, :]

    def predict_batch(self, X: npt.ArrayLike, cutoff: float = 0.001) -> FloatArray:
        """
        Predict many inputs at once.

        Parameters
        ----------
        X : array_like, shape (n_queries, n_in)
            Query inputs, one per row.
        cutoff : float, default 0.001
            RFs with activation <= cutoff are ignored.

        Returns
        -------
        ndarray, shape (n_queries, n_out)
            The values of :meth:`predict` on every row, to rounding (the distances are
            expanded into matrix products).

        """
        a = np.asarray(X, dtype=float)
        if a.ndim == 1 and self._n_in == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != self._n_in:
            raise ValueError(f'X must have shape (n_queries, {self._n_in}), got {a.shape}')
        if not np.isfinite(a).all():
            raise ValueError('X must be finite (no NaN or infinity)')
        c = self._check_cutoff(cutoff)
        xn = a / self._norm_in
        out = np.zeros((a.shape[0], self._n_out))
        chunk = 2048
        for d in range(self._n_out):
            cache = self._batch_cache(d)
            if cache is None:
                continue
            for start in range(0, a.shape[0], chunk):
                out[start:start + chunk, d] = self._batch_chunk(cache, xn[start:start + chunk],
                                                                c)
        return out * self._norm_out

    def _batch_cache(self, d: int) -> tuple[FloatArray, ...] | None:
        """Per-sub-model matrices for batch prediction, rebuilt after the model changed."""
        cached = self._slope_cache[d]
        if cached is not None and cached[0] == self._version:
            return cached[1]
        st = self._state[d]
        k = self._k[d]
        trust = (st[self._r_trust, :k] > 0.0).nonzero()[0]
        if trust.size == 0:
            self._slope_cache[d] = (self._version, None)
            return None
        self._ensure_slopes(st, trust)
        n = self._n_in
        g = st.take(trust, axis=1)
        kk = trust.size
        c = g[self._sl['c']]                                   # (n, kk)
        # Columns of the linear model: [1, offset, slope]; num = w @ that.
        lin = np.empty((kk, n + 2))
        lin[:, 0] = 1.0
        lin[:, 1] = g[self._row['offset']]
        lin[:, 2:] = g[self._sl['slope']].T
        # q = x^T D x - 2 x^T D c + c^T D c, as matrix products over the queries.
        if self._diag_q:
            dd = g[self._sl_Dd]                                 # (n, kk)
            quad = dd.copy()                                    # multiplies x_j^2
            dc = dd * c
        else:
            D = g[self._sl['D']].reshape(n, n, kk)
            quad = D.reshape(n * n, kk).copy()                  # multiplies x_i x_j
            dc = _ADD(D * c[None, :, :], 1)                     # (D c)_i
        lin_q = -2.0 * dc
        cdc = _ADD(c * dc, 0)
        res = (quad, lin_q, cdc, lin)
        self._slope_cache[d] = (self._version, res)
        return res

    def _batch_chunk(self, cache: tuple[FloatArray, ...], xn: FloatArray,
                     cutoff: float) -> FloatArray:
        quad, lin_q, cdc, lin = cache
        n = self._n_in
        b = xn.shape[0]
        if self._diag_q:
            q = (xn * xn) @ quad
        else:
            q = (xn[:, :, None] * xn[:, None, :]).reshape(b, n * n) @ quad
        q += xn @ lin_q
        q += cdc
        if self._gauss:
            q *= -0.5
            w = np.exp(q, out=q)
        else:
            t = np.multiply(q, -0.25, out=q)
            t += 1.0
            np.maximum(t, 0.0, out=t)
            w = np.multiply(t, t, out=t)
        np.copyto(w, 0.0, where=w <= cutoff)
        acc = w @ lin                                           # (b, n + 2)
        sw = acc[:, 0]
        num = acc[:, 1] + _ADD(acc[:, 2:] * xn, 1)
        out = np.zeros(b)
        np.divide(num, sw, out=out, where=sw > 0.0)
        return out

    # ------------------------------------------------------------------ persistence

    def save(self, path: str | os.PathLike[str]) -> None:
        """
        Write the model to ``path`` in the package's versioned .npz format, atomically.

        The file is written to a temporary file in the same directory, flushed to disk and
        renamed over ``path``, so a crash leaves either the old or the new file.
        """
        arrays: dict[str, np.ndarray] = {
            'format': np.array(FORMAT_NAME),
            'version': np.array(FORMAT_VERSION, dtype=np.int64),
            'n_in': np.array(self._n_in, dtype=np.int64),
            'n_out': np.array(self._n_out, dtype=np.int64),
            'n_data': np.array(self.n_data, dtype=np.int64),
            'mean_x': self.mean_x,
            'var_x': self.var_x,
            'num_rfs': np.array(self._k, dtype=np.int64),
            'n_pruned': np.array(self._n_pruned, dtype=np.int64),
        }
        scal = {}
        for k, v in self._p.items():
            if isinstance(v, np.ndarray):
                arrays['param_' + k] = v.copy()
            else:
                scal[k] = v
        arrays['params_json'] = np.array(json.dumps(scal, sort_keys=True))
        for d in range(self._n_out):
            st = self._state[d][:, :self._k[d]]
            for name in _SAVED_FIELDS:
                a, b, _ = self._layout[name]
                arrays[f'rf{d}_{name}'] = st[a:b].copy()
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        data = buf.getvalue()
        write_bytes_atomically(path, data)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LWPR:
        """
        Read a model written by :meth:`save`.

        Sizes and shapes are checked against limits before anything is allocated (a crafted
        file must not exhaust memory): at most 64 MiB of file, 128 MiB of arrays, 256 inputs
        and outputs, 1e6 receptive fields per output, no member the format does not have.

        Raises
        ------
        ValueError
            If the file is truncated, corrupt, beyond those limits, not an LWPR file of this
            package or of another format version.  Nothing is modified: a new model is
            returned only on success.
        FileNotFoundError
            If ``path`` does not exist.

        """
        path = os.fspath(path)
        max_dim, max_rfs = 256, 1_000_000
        fields = set(_SAVED_FIELDS)
        scalars = {'format', 'version', 'n_in', 'n_out', 'n_data', 'mean_x', 'var_x', 'num_rfs',
                   'n_pruned', 'params_json'}

        def known(name: str) -> bool:
            head, _, field = name.partition('_')
            return (name in scalars or name.startswith('param_')
                    or (head[:2] == 'rf' and head[2:].isdigit() and field in fields))

        try:
            data = read_npz(path, max_file_bytes=64 << 20, max_member_bytes=128 << 20,
                            max_total_bytes=128 << 20, known=known)
        except ValueError as exc:
            raise ValueError(f'not a readable LWPR model file ({exc})') from None
        try:
            fmt = str(data['format'])
            version = int(data['version'])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f'{path}: not an LWPR model file of {FORMAT_NAME}') from None
        if fmt != FORMAT_NAME:
            raise ValueError(f'{path}: not an LWPR model file ({fmt!r})')
        if version != FORMAT_VERSION:
            raise ValueError(f'{path}: unsupported LWPR file version {version} '
                             f'(this code reads version {FORMAT_VERSION})')
        try:
            # What the constructor and the RF tables allocate must agree with the arrays read.
            n_in, n_out = int(data['n_in']), int(data['n_out'])
            if not (1 <= n_in <= max_dim and 1 <= n_out <= max_dim):
                raise ValueError(f'n_in {n_in} and n_out {n_out} must be in 1..{max_dim}')
            num = np.asarray(data['num_rfs'])
            if num.shape != (n_out,) or num.dtype.kind not in 'iu':
                raise ValueError(f'num_rfs has shape {num.shape}, expected ({n_out},)')
            for d, k in enumerate(num.tolist()):
                if not 0 <= k <= max_rfs:
                    raise ValueError(f'num_rfs[{d}] = {k} is not in 0..{max_rfs}')
                for name in _SAVED_FIELDS:
                    shape = np.shape(data[f'rf{d}_{name}'])
                    if len(shape) != 2 or shape[1] != k:
                        raise ValueError(f'rf{d}_{name} has shape {shape}, expected '
                                         f'(rows, {k})')
            return cls._from_arrays(data)
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise ValueError(f'{path}: corrupt LWPR model file ({exc})') from None

    @classmethod
    def _from_arrays(cls, data: dict[str, np.ndarray]) -> LWPR:
        n_in = int(data['n_in'])
        n_out = int(data['n_out'])
        scal = json.loads(str(data['params_json']))
        if not isinstance(scal, dict):
            raise ValueError('params_json is not a dict')
        params: dict[str, Any] = dict(scal)
        for name in ('norm_in', 'norm_out', 'init_alpha', 'init_D'):
            params[name] = np.array(data['param_' + name], dtype=float)
        model = cls(n_in, n_out, **params)
        init_m = np.array(data['param_init_M'], dtype=float)
        if init_m.shape != (n_in, n_in) or not np.all(np.isfinite(init_m)):
            raise ValueError('param_init_M has the wrong shape')
        model._p['init_M'] = init_m
        model._fresh = model._fresh_column()
        model.n_data = int(data['n_data'])
        model._mx = np.array(data['mean_x'], dtype=float).reshape(n_in).tolist()
        model._vx = np.array(data['var_x'], dtype=float).reshape(n_in).tolist()
        num = np.array(data['num_rfs'], dtype=np.int64).reshape(n_out)
        pruned = np.array(data['n_pruned'], dtype=np.int64).reshape(n_out)
        for d in range(n_out):
            k = int(num[d])
            if k < 0:
                raise ValueError('negative RF count')
            cap = max(_GROW, -(-k // _GROW) * _GROW)
            st = np.zeros((model._n_rows, cap))
            for name in _SAVED_FIELDS:
                a, b, _ = model._layout[name]
                arr = np.asarray(data[f'rf{d}_{name}'])
                if arr.shape != (b - a, k) or arr.dtype != np.float64:
                    raise ValueError(f'rf{d}_{name} has shape {arr.shape}, '
                                     f'expected {(b - a, k)}')
                if not np.all(np.isfinite(arr)):
                    raise ValueError(f'rf{d}_{name} is not finite')
                st[a:b, :k] = arr
            n_reg = st[model._row['n_reg'], :k]
            if np.any((n_reg < 1) | (n_reg > n_in) | (n_reg != np.round(n_reg))):
                raise ValueError('invalid number of projections')
            model._state[d] = st
            model._k[d] = k
            model._n_pruned[d] = int(pruned[d])
            model._refresh_caches(d)
        return model

    def _refresh_caches(self, d: int) -> None:
        """Mark the cached local models of every RF of output d stale (after loading)."""
        self._state[d][self._r_dirty, :self._k[d]] = 1.0
