"""
Conformance of vsa_ros.core.lwpr against traces of the reference C library.

The traces (test/data/lwpr_golden/, lwpr-reference.md "Golden traces") were made with the
reference library 1.2.6 through its Python binding; the expected values are the reference's own
outputs, never produced by the code under test.
"""

import json
import os

import numpy as np
import pytest

from vsa_ros.core.lwpr import LWPR

GOLDEN = os.path.join(os.path.dirname(__file__), '..', 'data', 'lwpr_golden')


def _replay(name):
    data = np.load(os.path.join(GOLDEN, f'{name}.npz'))
    settings = json.loads(str(data['settings']))
    model = LWPR(int(data['n_in']), int(data['n_out']), **settings)
    steps = len(data['X'])
    yp_pre = np.empty_like(data['yp_pre'])
    yp_upd = np.empty_like(data['yp_update'])
    rfs = np.empty_like(data['num_rfs'])
    for i in range(steps):
        yp_pre[i] = model.predict(data['X'][i], cutoff=0.001)
        yp_upd[i] = model.update(data['X'][i], data['Y'][i])
        rfs[i] = model.num_rfs
    return data, model, yp_pre, yp_upd, rfs


@pytest.mark.parametrize('name', ['P1', 'P2'])
def test_golden_stream(name):
    data, model, yp_pre, yp_upd, rfs = _replay(name)
    # RF-count trace: identical at every one of the 5000 steps.
    np.testing.assert_array_equal(rfs, data['num_rfs'])
    # Per-step prediction before and fit after each update: 1e-8 for the first 500 steps
    # (the acceptance target) and, as measured, for the whole stream.
    np.testing.assert_allclose(yp_pre[:500], data['yp_pre'][:500], rtol=0, atol=1e-10)
    np.testing.assert_allclose(yp_upd[:500], data['yp_update'][:500], rtol=0, atol=1e-10)
    np.testing.assert_allclose(yp_pre, data['yp_pre'], rtol=0, atol=1e-10)
    np.testing.assert_allclose(yp_upd, data['yp_update'], rtol=0, atol=1e-10)
    # Final test-set predictions and confidences (cutoff 0.001).
    pred = np.array([model.predict(x) for x in data['Xtest']])
    conf = np.array([model.predict_conf(x)[1] for x in data['Xtest']])
    np.testing.assert_allclose(pred, data['Ytest_pred'], rtol=0, atol=1e-10)
    np.testing.assert_allclose(conf, data['Ytest_conf'], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.predict_batch(data['Xtest']), data['Ytest_pred'],
                               rtol=0, atol=1e-10)
