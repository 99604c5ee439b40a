"""
Accuracy of vsa_ros.core.lwpr on the 2-D cross benchmark (lwpr-reference.md §3).

Protocol P1 of the reference library (example_c/cross.c): 20 epochs of 1000 fresh uniform
samples with noise U(-0.05, 0.05); init_D = 50 I, init_alpha = 250, w_gen = 0.2; test on the
noise-free 41 x 41 grid with cutoff 0.001; nMSE = MSE / population variance of f on the grid.
The reference library gives 0.0231 +- 0.0009 with 55.8 +- 2.3 RFs (10 seeds, §3.4).
"""

import numpy as np
import pytest

from vsa_ros.core.lwpr import LWPR


def cross(x):
    """Cross function of §3.1, rows of x in [-1, 1]^2."""
    x1, x2 = x[..., 0], x[..., 1]
    return np.maximum.reduce([np.exp(-10.0 * x1 ** 2), np.exp(-50.0 * x2 ** 2),
                              1.25 * np.exp(-5.0 * (x1 ** 2 + x2 ** 2))])


def grid():
    g = np.linspace(-1.0, 1.0, 41)
    return np.array([(a, b) for a in g for b in g])


def test_grid_variance_matches_spec():
    # §3.1: var(f on grid) = 0.142092 (population variance), mean 0.3806.
    f = cross(grid())
    assert abs(f.var() - 0.142092) < 5e-6
    assert abs(f.mean() - 0.3806) < 5e-5


@pytest.mark.slow
def test_cross_p1_five_seeds():
    xt = grid()
    ft = cross(xt)
    nmse, nrf = [], []
    for seed in range(5):
        rng = np.random.default_rng(seed)
        model = LWPR(2, 1, init_D=50.0 * np.eye(2), init_alpha=250.0, w_gen=0.2)
        for _ in range(20):
            x = rng.uniform(-1.0, 1.0, size=(1000, 2))
            y = cross(x) + rng.uniform(-0.05, 0.05, size=1000)
            for xi, yi in zip(x, y):
                model.update(xi, yi)
        pred = model.predict_batch(xt, cutoff=0.001)[:, 0]
        nmse.append(np.mean((pred - ft) ** 2) / ft.var())
        nrf.append(model.num_rfs[0])
    print(f'cross P1: nMSE {np.mean(nmse):.4f} +- {np.std(nmse):.4f}, '
          f'RFs {np.mean(nrf):.1f} +- {np.std(nrf):.1f}  (per seed {nmse}, {nrf})')
    assert np.mean(nmse) <= 0.025
    assert 50 <= np.mean(nrf) <= 62
