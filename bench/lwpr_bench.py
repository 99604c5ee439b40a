#!/usr/bin/env python3
"""
Speed of vsa_ros.core.lwpr on the trained 2-D cross model (lwpr-reference.md §4.2).

Trains a model with the P1 settings (init_D = 50 I, init_alpha = 250, w_gen = 0.2) on 20 epochs
of 1000 fresh samples (about 55 RFs), then prints the median time per update, per predict and
per predict_conf (median of batches of single calls), and queries per second of predict_batch
on 10 000 inputs.  Targets: update <= 50 us, predict <= 20 us, batch >= 1e6 queries/s.
As a same-run baseline for this noisy shared machine it also times one small numpy operation.
Last, the same for a model with two outputs (the cross and -0.5 times it), the shape of the
controller's residual models (LWPR(2, 2)), whose outputs are updated together.

Usage: bench/lwpr_bench.py [--seed N] [--full]   (--full: P2 settings, full D + meta)
"""

import argparse
from pathlib import Path
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsa_ros.core.lwpr import LWPR  # noqa: E402


def cross(x):
    """Cross function of lwpr-reference.md §3.1."""
    x1, x2 = x[..., 0], x[..., 1]
    return np.maximum.reduce([np.exp(-10.0 * x1 ** 2), np.exp(-50.0 * x2 ** 2),
                              1.25 * np.exp(-5.0 * (x1 ** 2 + x2 ** 2))])


def per_call(fn, args, batches=9):
    """
    Return the median and min over batches of the mean CPU time per call [us].

    CPU time of this process (time.process_time) rather than wall time, because the 2 cores
    are shared with other jobs and wall time then includes the time spent descheduled.
    """
    times = []
    n = len(args)
    for _ in range(batches):
        t0 = time.process_time()
        for a in args:
            fn(*a)
        times.append((time.process_time() - t0) / n * 1e6)
    return statistics.median(times), min(times)


def main():
    """Train, time and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--full', action='store_true', help='P2 settings (full D, meta)')
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    if args.full:
        params = {'init_D': 25.0 * np.eye(2), 'init_alpha': 250.0, 'w_gen': 0.2,
                  'diag_only': False, 'meta': True, 'meta_rate': 250.0}
    else:
        params = {'init_D': 50.0 * np.eye(2), 'init_alpha': 250.0, 'w_gen': 0.2}
    model = LWPR(2, 1, **params)
    t0 = time.perf_counter()
    train_data = []
    for _ in range(20):
        x = rng.uniform(-1.0, 1.0, size=(1000, 2))
        y = cross(x) + rng.uniform(-0.05, 0.05, size=1000)
        train_data.append((x, y))
        for xi, yi in zip(x, y):
            model.update(xi, [yi])
    train = time.perf_counter() - t0
    print(f'settings: {"P2 (full D + meta)" if args.full else "P1 (diag)"}; '
          f'trained 20000 updates in {train:.1f} s ({train / 20000 * 1e6:.1f} us/update '
          f'while growing), {model.num_rfs[0]} RFs')

    z = np.ones(7)
    base, _ = per_call(lambda a: a * a, [(z,)] * 5000)
    print(f'baseline: one numpy multiply on 7 floats {base:.2f} us')

    x = rng.uniform(-1.0, 1.0, size=(2000, 2))
    y = cross(x) + rng.uniform(-0.05, 0.05, size=2000)
    upd = [(xi, [yi]) for xi, yi in zip(x, y)]
    qry = [(xi,) for xi in x]
    med, lo = per_call(model.update, upd, batches=5)
    print(f'update:        median {med:7.2f} us  (min {lo:.2f})   target <= 50 us')
    med, lo = per_call(model.predict, qry)
    print(f'predict:       median {med:7.2f} us  (min {lo:.2f})   target <= 20 us')
    med, lo = per_call(model.predict_conf, qry)
    print(f'predict_conf:  median {med:7.2f} us  (min {lo:.2f})')
    med, lo = per_call(model.predict_J, qry)
    print(f'predict_J:     median {med:7.2f} us  (min {lo:.2f})')
    # Control-loop pattern: predict right after an update, so the cached local models of the
    # RFs just updated are rebuilt inside predict.
    both = [(xi, [yi]) for xi, yi in zip(x, y)]
    med, lo = per_call(lambda xi, yi: (model.update(xi, yi), model.predict(xi)), both,
                       batches=5)
    print(f'update + predict pair: median {med:7.2f} us  (min {lo:.2f})')
    xb = rng.uniform(-1.0, 1.0, size=(10000, 2))
    model.predict_batch(xb)                      # builds the per-model cache once
    times = []
    for _ in range(9):
        t0 = time.process_time()
        model.predict_batch(xb)
        times.append(time.process_time() - t0)
    med = statistics.median(times)
    print(f'predict_batch: {10000 / med:,.0f} queries/s on 10 000 inputs '
          f'(median of 9; best {10000 / min(times):,.0f})   target >= 1,000,000')
    # Cold batch: the model changed just before (cache rebuilt inside the timed call).
    t0 = time.process_time()
    model.update(x[0], [y[0]])
    model.predict_batch(xb)
    cold = time.process_time() - t0
    print(f'predict_batch after an update (cache rebuilt): {10000 / cold:,.0f} queries/s')

    model2 = LWPR(2, 2, **params)
    for xt, yt in train_data:
        for xi, yi in zip(xt, yt):
            model2.update(xi, [yi, -0.5 * yi])
    upd2 = [(xi, [yi, -0.5 * yi]) for xi, yi in zip(x, y)]
    med, lo = per_call(model2.update, upd2, batches=5)
    print(f'two outputs, {model2.num_rfs} RFs: update median {med:7.2f} us  (min {lo:.2f})')
    med, lo = per_call(model2.predict, qry)
    print(f'two outputs: predict median {med:7.2f} us  (min {lo:.2f})')


if __name__ == '__main__':
    main()
