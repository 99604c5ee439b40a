#!/usr/bin/env python3
"""
Speed of vsa_ros.core.lwpr (numba kernels) beside the numpy implementation it replaced.

Both models are trained with the P1 settings (init_D = 50 I, init_alpha = 250, w_gen = 0.2) on
the same 20 epochs of 1000 fresh samples of the 2-D cross (about 55 RFs,
lwpr-reference.md §4.2), then timed on the same calls, batch by batch in turn (this 2-core
machine is shared and noisy): update, predict, predict_conf, predict_J, an update + predict
pair, predict_batch on 10 000 inputs (compiled: serial and on numba's threads, by batch size),
how late a sleeping thread wakes beside one that learns (the GIL), and update and predict for a
model with two outputs (the cross and -0.5 times it), the shape of the controller's residual
models (LWPR(2, 2)).  The baseline is bench/lwpr_numpy_baseline.py, the
numpy code as of commit 735d015, run in this process.  Targets (issue 12): update <= 2.5 us,
predict <= 1.2 us, LWPR(2, 2) update <= 4 us, predict_batch >= 3e6 queries/s, set on a machine
whose numpy multiply of 7 floats (the speed probe printed first) took 0.35 us: every figure is
also printed scaled by 0.35 us / this machine's probe (column "at 0.35"), for comparison with
those targets on a slower or busier machine.  The probe is re-measured beside each timed call
(interleaved), since the load of a shared machine changes within a run.

First it prints the compile times: the import of vsa_ros.core.lwpr in a fresh interpreter with
an empty numba cache (cold: what the install step pays once), again with that cache (warm), and
with the cache the installed package uses (what a node pays at its start).

Usage: bench/lwpr_bench.py [--seed N] [--full] [--no-compile]
  --full: P2 settings (full D + meta); --no-compile: skip the compile-time subprocesses.
"""

import argparse
import importlib
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'bench'))

from vsa_ros.core import lwpr_kernels  # noqa: E402
from vsa_ros.core.lwpr import LWPR  # noqa: E402

NumpyLWPR = importlib.import_module('lwpr_numpy_baseline').LWPR

IMPORT_TIMER = ('import time; t = time.perf_counter(); import vsa_ros.core.lwpr; '
                'print(time.perf_counter() - t)')


def cross(x):
    """Cross function of lwpr-reference.md §3.1."""
    x1, x2 = x[..., 0], x[..., 1]
    return np.maximum.reduce([np.exp(-10.0 * x1 ** 2), np.exp(-50.0 * x2 ** 2),
                              1.25 * np.exp(-5.0 * (x1 ** 2 + x2 ** 2))])


def import_time(cache_dir=None):
    """Return the wall time [s] of importing vsa_ros.core.lwpr in a fresh interpreter."""
    env = dict(os.environ)
    if cache_dir is not None:
        env['NUMBA_CACHE_DIR'] = cache_dir
    out = subprocess.run([sys.executable, '-c', IMPORT_TIMER], env=env, cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return float(out.split()[-1])


def print_compile_times():
    """Print cold and warm import times of the kernels, and where the cache lives."""
    numba_only = subprocess.run(
        [sys.executable, '-c', 'import time; t = time.perf_counter(); import numba; '
         'print(time.perf_counter() - t)'], check=True, capture_output=True, text=True)
    with tempfile.TemporaryDirectory() as cache:
        cold = import_time(cache)
        warm = import_time(cache)
    installed = import_time()
    print(f'compile: cold import (empty cache) {cold:.1f} s; warm import {warm:.2f} s; '
          f'with the default cache {installed:.2f} s (numba alone '
          f'{float(numba_only.stdout.split()[-1]):.2f} s); kernels: {lwpr_kernels.__file__}')


def interleaved(calls, batches):
    """
    Time each callable of ``calls`` (name -> (fn, list of argument tuples)) in turn.

    Returns name -> list of the mean CPU time per call [us] of each batch.  CPU time of this
    process (time.process_time), not wall time, because the 2 cores are shared with other jobs
    and wall time then includes the time spent descheduled.
    """
    times = {name: [] for name in calls}
    for _ in range(batches):
        for name, (fn, args) in calls.items():
            t0 = time.process_time()
            for a in args:
                fn(*a)
            times[name].append((time.process_time() - t0) / len(args) * 1e6)
    return times


#: The speed probe's time [us] on the machine of issue 12's targets.
PROBE_REFERENCE_US = 0.35
_PROBE = np.ones(7)


def probe_calls(count):
    """Return the speed probe (one numpy multiply of 7 floats) as ``interleaved`` calls."""
    return (lambda a: a * a, [(_PROBE,)] * count)


def report(label, times, target=None):
    """
    Print median and min of the compiled code and the baseline, their ratio, and the probe.

    ``times`` also holds the speed probe's batches ('probe'); the compiled figures are printed
    raw and scaled to the targets' machine (x 0.35 us / probe median).
    """
    new, old = times['new'], times['old']
    med_new, med_old = statistics.median(new), statistics.median(old)
    probe = statistics.median(times['probe'])
    scale = PROBE_REFERENCE_US / probe
    goal = f'   target <= {target} us' if target is not None else ''
    print(f'{label:26s} compiled {med_new:7.2f} us (min {min(new):.2f}; at 0.35 '
          f'{med_new * scale:5.2f}, min {min(new) * scale:.2f})   numpy {med_old:8.2f} us '
          f'(min {min(old):.2f})   x{med_old / med_new:5.0f}   probe {probe:.2f} us '
          f'(min {min(times["probe"]):.2f}){goal}')


def compare(label, new_fn, old_fn, args, batches, target=None):
    """Time a compiled call, its baseline and the speed probe, interleaved batch by batch."""
    calls = {'new': (new_fn, args), 'old': (old_fn, args), 'probe': probe_calls(len(args))}
    report(label, interleaved(calls, batches), target)


def print_batch_scaling(model, rng):
    """Print predict_batch's serial and parallel kernels by batch size (wall time, best of)."""
    par = model._par
    tab = lwpr_kernels.linear_models(model._rf, model._meta, 2)
    print(f'predict_batch kernels, queries/s by batch size (wall time, best of 15; parallel on '
          f"numba's {numba.get_num_threads()} threads, "
          f'{numba.threading_layer()} layer):')
    for size in (64, 256, 1024, 2048, 4096, 10000, 100000):
        xn = np.ascontiguousarray(rng.uniform(-1.0, 1.0, size=(size, 2)) / model._norm_in)
        out = np.empty((size, 1))
        rates = {}
        for name, fn in (('serial', lwpr_kernels.predict_batch),
                         ('parallel', lwpr_kernels.predict_batch_parallel)):
            best = []
            for _ in range(15):
                t0 = time.perf_counter()
                fn(tab, par, xn, 0.001, lwpr_kernels.q_skip(0.001, True), out)
                best.append(time.perf_counter() - t0)
            rates[name] = size / min(best)
        print(f'  {size:6d}: serial {rates["serial"]:12,.0f}   parallel '
              f'{rates["parallel"]:12,.0f}')


def wake_delays(count=300, period=0.001):
    """Return the delays [s] past ``period`` with which this thread wakes from time.sleep."""
    out = []
    for _ in range(count):
        t0 = time.perf_counter()
        time.sleep(period)
        out.append(time.perf_counter() - t0 - period)
    return out


def print_wake_delays(models, samples):
    """
    Print how late a timer thread wakes while another thread learns (an executor's view).

    A thread waking from sleep needs the GIL.  The update kernels release it while they run,
    so the sleeper gets it within microseconds; the numpy code holds it but for the interpreter's
    switch interval (sys.getswitchinterval(), 5 ms).
    """
    delays = {'alone': wake_delays()}
    for name, model in models.items():
        stop = threading.Event()

        def learn(model=model):
            while not stop.is_set():
                for x, y in samples:
                    model.update(x, y)

        thread = threading.Thread(target=learn)
        thread.start()
        delays[name] = wake_delays()
        stop.set()
        thread.join()
    text = ', '.join(f'{label} {statistics.median(delays[key]) * 1e3:.2f} / '
                     f'{np.percentile(delays[key], 99) * 1e3:.2f} ms'
                     for key, label in (('alone', 'no learner'), ('new', 'compiled learner'),
                                        ('old', 'numpy learner')))
    print(f'1 ms sleep in a thread beside one that learns, wake-up delay median / p99: {text}')


def main():
    """Train, time and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--full', action='store_true', help='P2 settings (full D, meta)')
    ap.add_argument('--no-compile', action='store_true', help='skip the compile-time runs')
    args = ap.parse_args()
    if not args.no_compile:
        print_compile_times()
    rng = np.random.default_rng(args.seed)
    if args.full:
        params = {'init_D': 25.0 * np.eye(2), 'init_alpha': 250.0, 'w_gen': 0.2,
                  'diag_only': False, 'meta': True, 'meta_rate': 250.0}
    else:
        params = {'init_D': 50.0 * np.eye(2), 'init_alpha': 250.0, 'w_gen': 0.2}
    model = LWPR(2, 1, **params)
    base = NumpyLWPR(2, 1, **params)
    train_data = []
    for _ in range(20):
        x = rng.uniform(-1.0, 1.0, size=(1000, 2))
        y = cross(x) + rng.uniform(-0.05, 0.05, size=1000)
        train_data.append((x, y))
    spent = {}
    for name, m in (('new', model), ('old', base)):
        t0 = time.process_time()
        for x, y in train_data:
            for xi, yi in zip(x, y):
                m.update(xi, [yi])
        spent[name] = time.process_time() - t0
    print(f'settings: {"P2 (full D + meta)" if args.full else "P1 (diag)"}; trained 20000 '
          f'updates (while growing) in {spent["new"]:.2f} s compiled, {spent["old"]:.1f} s numpy; '
          f'{model.num_rfs[0]} RFs (numpy {base.num_rfs[0]})')
    mul = interleaved({'mul': probe_calls(5000)}, 9)['mul']
    print(f'machine: one numpy multiply on 7 floats (the speed probe) '
          f'{statistics.median(mul):.2f} us (min {min(mul):.2f}; {PROBE_REFERENCE_US} us on the '
          f'targets\' machine: figures "at 0.35" are scaled by {PROBE_REFERENCE_US} / probe)')

    x = rng.uniform(-1.0, 1.0, size=(2000, 2))
    y = cross(x) + rng.uniform(-0.05, 0.05, size=2000)
    upd = [(xi, [yi]) for xi, yi in zip(x, y)]
    qry = [(xi,) for xi in x]
    compare('update', model.update, base.update, upd, 7, 2.5)
    compare('predict', model.predict, base.predict, qry, 9, 1.2)
    compare('predict_conf', model.predict_conf, base.predict_conf, qry, 9)
    compare('predict_J', model.predict_J, base.predict_J, qry, 9)
    # Control-loop pattern: predict right after an update.
    compare('update + predict pair', lambda xi, yi: (model.update(xi, yi), model.predict(xi)),
            lambda xi, yi: (base.update(xi, yi), base.predict(xi)), upd, 7)
    np.testing.assert_allclose(model.predict_batch(x), base.predict_batch(x), atol=1e-9)

    xb = rng.uniform(-1.0, 1.0, size=(10000, 2))
    rates = {}
    probe_fn, probe_args = probe_calls(10000)
    for _ in range(9):
        for name, m in (('new', model), ('old', base)):
            t0 = time.perf_counter()
            m.predict_batch(xb)
            rates.setdefault(name, []).append(10000 / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for a in probe_args:
            probe_fn(*a)
        rates.setdefault('probe', []).append((time.perf_counter() - t0) / 1e4 * 1e6)
    probe = statistics.median(rates['probe'])
    print(f'predict_batch, 10 000 inputs: compiled {statistics.median(rates["new"]):12,.0f} '
          f'queries/s (best {max(rates["new"]):,.0f}; at 0.35 '
          f'{statistics.median(rates["new"]) * probe / PROBE_REFERENCE_US:,.0f})   numpy '
          f'{statistics.median(rates["old"]):10,.0f} (best {max(rates["old"]):,.0f})   probe '
          f'{probe:.2f} us   target >= 3,000,000 (wall time, median of 9)')
    print_batch_scaling(model, rng)
    print_wake_delays({'new': model, 'old': base}, upd[:200])

    model2 = LWPR(2, 2, **params)
    base2 = NumpyLWPR(2, 2, **params)
    for xt, yt in train_data:
        for xi, yi in zip(xt, yt):
            model2.update(xi, [yi, -0.5 * yi])
            base2.update(xi, [yi, -0.5 * yi])
    upd2 = [(xi, [yi, -0.5 * yi]) for xi, yi in zip(x, y)]
    print(f'two outputs, {model2.num_rfs} RFs (numpy {base2.num_rfs}):')
    compare('LWPR(2, 2) update', model2.update, base2.update, upd2, 7, 4)
    compare('LWPR(2, 2) predict', model2.predict, base2.predict, qry, 9)


if __name__ == '__main__':
    main()
