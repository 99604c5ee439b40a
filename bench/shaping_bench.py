#!/usr/bin/env python3
"""
Benchmark of Cartesian stiffness shaping (vsa_ros.core.shaping), side by side with a baseline.

The baseline is plain scipy SLSQP with its default finite-difference gradients (no `jac` for
the objective or the constraint) on the same problem (the same scaled squared eq. 13 objective
function, the same scaled position constraint, bounds, SLSQP options) and the same starts. It is
timed twice: on the solver's own allocation-light objective code (so only the gradients differ)
and on a straightforward objective written with the public PlanarArm API (what a user
transcribing the article would write). Everything runs in one process, interleaved, so the noise
of a shared machine hits both sides alike.

Figures printed:

1. Table 1-2 cases (method.md), single start from each case's q0 with k0 = 5 N*m/rad: median
   solve time, norms reached, speed-up over the baseline (targets: >= 10x, <= 4 ms).
2. Random reachable targets (200 random (q, k) within the bounds, seed 2024): the multi-start
   default's median / mean time and success rate (norm <= 1e-3 N/m and position <= 1e-6 m).
3. Trajectory shaping: solutions per second on a 200-point path (target >= 200/s).

Usage: .venv/bin/python bench/shaping_bench.py [--repeats N] [--random N] [--fd-random N]

"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import statistics
import time

import numpy as np
from scipy.optimize import minimize

from vsa_ros.core import shaping
from vsa_ros.core.kinematics import PlanarArm, SingularConfigurationError

# method.md Tables 1 and 2, the same file the tests read.
TABLE_CASES = [tuple(tuple(v) if isinstance(v, list) else v for v in case) for case in
               json.loads((Path(__file__).resolve().parents[1] / 'test' / 'data' /
                           'article_tables.json').read_text())['cases']]
K0 = 5.0


class _PublicApiObjective:
    """The same scaled objective and constraint, written with the public PlanarArm API."""

    def __init__(self, arm: PlanarArm, position, target, weights) -> None:
        self.arm = arm
        self.position = np.asarray(position, dtype=float)
        self.target = np.asarray(target, dtype=float)
        self.a, self.b = weights
        self.f_scale = 1.0 / max(self.a * target[0, 0] ** 2 + self.b * target[1, 1] ** 2, 1.0)
        self.p_scale = 1.0 / arm.max_reach
        self.n = arm.n_joints

    def fun(self, x):
        try:
            stiffness = self.arm.cartesian_stiffness(x[:self.n], x[self.n:])
        except SingularConfigurationError:
            return 1e30
        err = self.target - stiffness
        return (self.a * err[0, 0] ** 2 + self.b * err[1, 1] ** 2) * self.f_scale

    def con(self, x):
        return (self.arm.fk(x[:self.n]) - self.position) * self.p_scale


def _bounds(arm: PlanarArm):
    return [tuple(b) for b in np.vstack((arm.joint_limits, arm.stiffness_limits))]


def _fd_solve(fun, con, x0, bounds, opts):
    """Plain SLSQP: scipy's finite differences for the objective and the constraint."""
    res = minimize(fun, x0, method='SLSQP', bounds=bounds,
                   constraints=({'type': 'eq', 'fun': con},),
                   options={'maxiter': opts['maxiter'], 'ftol': opts['ftol']})
    return res


def _evaluate(arm: PlanarArm, x, position, target, weights):
    n = arm.n_joints
    x = np.clip(x, [b[0] for b in _bounds(arm)], [b[1] for b in _bounds(arm)])
    p = arm.fk(x[:n])
    try:
        stiffness = arm.cartesian_stiffness(x[:n], x[n:])
    except SingularConfigurationError:
        return float(np.hypot(*(p - position))), math.inf
    err = target - stiffness
    a, b = weights
    return float(np.hypot(*(p - position))), math.sqrt(a * err[0, 0] ** 2 + b * err[1, 1] ** 2)


def _timed(times, key, func):
    """Call func, append (wall, CPU) seconds to times[key], return its result."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = func()
    times[key].append((time.perf_counter() - wall, time.process_time() - cpu))
    return result


def bench_tables(arm: PlanarArm, repeats: int) -> None:
    opts = dict(shaping._DEFAULT_OPTIONS)
    bounds = _bounds(arm)
    print('1. Table 1-2 cases, single start from q0 (k0 = 5 N*m/rad); times are medians of '
          f'{repeats} runs')
    print(f'{"case":6} {"article":>9} {"analytic":>10} {"t [ms]":>8} {"FD same":>10} '
          f'{"t [ms]":>8} {"FD public":>10} {"t [ms]":>8} {"it":>4} {"it FD":>5}')
    t_an, t_fd, t_pub, t_loose, loose, cpu_an, cpu_fd = [], [], [], [], [], [], []
    for name, pos, q0, kd, w, article in TABLE_CASES:
        position = np.array(pos)
        target = np.diag(kd)
        x0 = np.concatenate((q0, np.full(arm.n_joints, K0)))
        weights = np.array([w[0], w[1], 0.0], dtype=float)
        times = {'an': [], 'fd': [], 'pub': [], 'loose': []}
        for _ in range(repeats):
            res_an = _timed(times, 'an', lambda: shaping.shape_stiffness(
                arm, pos, kd, w, q0=q0, k0=[K0] * arm.n_joints, n_starts=1))
            problem = shaping._Problem(arm, position, target, weights)
            res_fd = _timed(times, 'fd', lambda: _fd_solve(problem.fun, problem.con, x0,
                                                           bounds, opts))
            res_loose = _timed(times, 'loose', lambda: _fd_solve(
                problem.fun, problem.con, x0, bounds, {'maxiter': opts['maxiter'],
                                                       'ftol': 1e-6}))
            public = _PublicApiObjective(arm, position, target, w)
            res_pub = _timed(times, 'pub', lambda: _fd_solve(public.fun, public.con, x0,
                                                             bounds, opts))
        _, norm_fd = _evaluate(arm, res_fd.x, position, target, w)
        _, norm_pub = _evaluate(arm, res_pub.x, position, target, w)
        err_loose, norm_loose = _evaluate(arm, res_loose.x, position, target, w)
        med = {key: statistics.median(t[0] for t in v) for key, v in times.items()}
        cpu_an.append(statistics.median(t[1] for t in times['an']))
        cpu_fd.append(statistics.median(t[1] for t in times['fd']))
        t_an.append(med['an'])
        t_fd.append(med['fd'])
        t_pub.append(med['pub'])
        t_loose.append(med['loose'])
        loose.append((name, norm_loose, err_loose, med['loose'], res_loose.nit))
        print(f'{name:6} {article:9.1e} {res_an.norm:10.2e} {med["an"] * 1e3:8.2f} '
              f'{norm_fd:10.2e} {med["fd"] * 1e3:8.2f} {norm_pub:10.2e} '
              f'{med["pub"] * 1e3:8.2f} {res_an.n_iterations:4d} {res_fd.nit:5d}')
    m_an, m_fd, m_pub = (statistics.median(v) for v in (t_an, t_fd, t_pub))
    print(f'median over the cases: analytic {m_an * 1e3:.2f} ms, FD same objective '
          f'{m_fd * 1e3:.2f} ms ({m_fd / m_an:.1f}x), FD public API {m_pub * 1e3:.2f} ms '
          f'({m_pub / m_an:.1f}x)')
    c_an, c_fd = statistics.median(cpu_an), statistics.median(cpu_fd)
    print(f'CPU time (process_time, less sensitive to other load): analytic {c_an * 1e3:.2f} ms, '
          f'FD same objective {c_fd * 1e3:.2f} ms ({c_fd / c_an:.1f}x)')
    m_loose = statistics.median(t_loose)
    print(f'FD same objective with the scipy default ftol = 1e-6 (stops early, looser): median '
          f'{m_loose * 1e3:.2f} ms ({m_loose / m_an:.1f}x the analytic solver); per case '
          'norm [N/m] / position error [m] / ms / iterations:')
    print('  ' + '; '.join(f'{n} {nm:.1e}/{pe:.0e}/{t * 1e3:.1f}/{it}'
                           for n, nm, pe, t, it in loose))
    print()


def random_targets(arm: PlanarArm, count: int, seed: int):
    rng = np.random.default_rng(seed)
    lo_q, hi_q = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    lo_k, hi_k = arm.stiffness_limits[:, 0], arm.stiffness_limits[:, 1]
    targets = []
    while len(targets) < count:
        q = rng.uniform(lo_q, hi_q)
        k = rng.uniform(lo_k, hi_k)
        try:
            stiffness = arm.cartesian_stiffness(q, k)
        except SingularConfigurationError:
            continue
        targets.append((arm.fk(q), np.array([stiffness[0, 0], stiffness[1, 1]])))
    return targets


def _fd_multistart(arm: PlanarArm, position, kd, q0, opts):
    """Run the solver's multi-start loop (same seeds, same early stop) on plain FD SLSQP."""
    problem = shaping._Problem(arm, position, np.diag(kd), np.array([1.0, 1.0, 0.0]))
    bounds = _bounds(arm)
    rng = np.random.default_rng(opts['seed'])
    n = arm.n_joints
    q_lo, q_hi = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    k_lo, k_hi = arm.stiffness_limits[:, 0], arm.stiffness_limits[:, 1]
    best = (math.inf, math.inf)
    for start in range(opts['n_starts']):
        if start == 0:
            q_start, k_start = q0, np.full(n, K0)
        else:
            q_start = rng.uniform(q_lo, q_hi)
            k_start = np.exp(rng.uniform(np.log(k_lo), np.log(k_hi)))
        x0 = np.concatenate((shaping._singular_nudge(arm, q_start, k_start), k_start))
        res = _fd_solve(problem.fun, problem.con, x0, bounds, opts)
        err, norm = _evaluate(arm, res.x, position, np.diag(kd), (1.0, 1.0))
        if err <= opts['position_tol'] and norm < best[1]:
            best = (err, norm)
        if err <= opts['position_tol'] and norm <= opts['objective_tol']:
            break
    return best, start + 1


def bench_random(arm: PlanarArm, count: int, fd_count: int) -> None:
    targets = random_targets(arm, count, seed=2024)
    q0 = np.full(arm.n_joints, 0.5)
    opts = dict(shaping._DEFAULT_OPTIONS)
    bounds = _bounds(arm)
    times, solved, starts = [], 0, []
    times_single, solved_single = [], 0
    times_fd, solved_fd = [], 0
    cpu_times = []
    for position, kd in targets:
        cpu = time.process_time()
        res = shaping.shape_stiffness(arm, position, kd, q0=q0)
        cpu_times.append(time.process_time() - cpu)
        times.append(res.solve_time)
        starts.append(res.n_starts)
        solved += res.position_error <= 1e-6 and res.norm <= 1e-3
        res1 = shaping.shape_stiffness(arm, position, kd, q0=q0, n_starts=1)
        times_single.append(res1.solve_time)
        solved_single += res1.position_error <= 1e-6 and res1.norm <= 1e-3
        problem = shaping._Problem(arm, position, np.diag(kd), np.array([1.0, 1.0, 0.0]))
        x0 = np.concatenate((q0, np.full(arm.n_joints, K0)))
        start = time.perf_counter()
        res_fd = _fd_solve(problem.fun, problem.con, x0, bounds, opts)
        times_fd.append(time.perf_counter() - start)
        err, norm = _evaluate(arm, res_fd.x, position, np.diag(kd), (1.0, 1.0))
        solved_fd += err <= 1e-6 and norm <= 1e-3
    print(f'2. {count} random reachable targets (seed 2024), fixed q0 = 0.5 rad, k0 = 5')
    print(f'multi-start default (n_starts={opts["n_starts"]}): solved {solved}/{count} '
          f'({100.0 * solved / count:.1f} %), median {statistics.median(times) * 1e3:.2f} ms, '
          f'mean {statistics.mean(times) * 1e3:.2f} ms, '
          f'p90 {np.percentile(times, 90) * 1e3:.1f} ms, mean starts {np.mean(starts):.2f}; '
          f'CPU median {statistics.median(cpu_times) * 1e3:.2f} ms, '
          f'mean {statistics.mean(cpu_times) * 1e3:.2f} ms')
    print(f'single start (analytic):  solved {solved_single}/{count}, median '
          f'{statistics.median(times_single) * 1e3:.2f} ms')
    print(f'single start (FD baseline): solved {solved_fd}/{count}, median '
          f'{statistics.median(times_fd) * 1e3:.2f} ms')
    fd_count = min(fd_count, count)
    times_ms, solved_ms, starts_ms = [], 0, []
    for position, kd in targets[:fd_count]:
        start = time.perf_counter()
        (err, norm), n_run = _fd_multistart(arm, position, kd, q0, opts)
        times_ms.append(time.perf_counter() - start)
        starts_ms.append(n_run)
        solved_ms += err <= 1e-6 and norm <= 1e-3
    print(f'multi-start, FD baseline (same seeds and early stop), first {fd_count} targets: '
          f'solved {solved_ms}/{fd_count}, median {statistics.median(times_ms) * 1e3:.2f} ms, '
          f'mean {statistics.mean(times_ms) * 1e3:.2f} ms, mean starts {np.mean(starts_ms):.2f}; '
          f'analytic on the same targets: median {statistics.median(times[:fd_count]) * 1e3:.2f}'
          f' ms, mean {statistics.mean(times[:fd_count]) * 1e3:.2f} ms')
    print()


def bench_trajectory(arm: PlanarArm, n_points: int = 200) -> None:
    s = np.linspace(0.0, 1.0, n_points)
    # A diagonal sweep across the workspace while the desired stiffness changes, starting at
    # the T2-1 target.
    positions = np.column_stack((0.0241 + 0.12 * s, 0.3564 - 0.15 * s))
    stiffnesses = np.column_stack((60.0 + 140.0 * s, 350.0 - 150.0 * s))
    q0 = (1.1472, 1.1272, -0.2472, 0.7154)
    # Start the timed run from a solution of the first point, as a running controller would.
    first = shaping.shape_stiffness(arm, positions[0], stiffnesses[0], q0=q0)
    start, cpu = time.perf_counter(), time.process_time()
    result = shaping.shape_trajectory(arm, positions, stiffnesses, q0=first.q, k0=first.k)
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    steps = np.max(np.abs(np.diff(result.q, axis=0)), axis=1)
    length = float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))
    print(f'3. trajectory shaping, {n_points} points along a {length:.3f} m path')
    print(f'{n_points / elapsed:.0f} solutions/s wall ({elapsed / n_points * 1e3:.2f} ms each), '
          f'{n_points / cpu:.0f} per CPU second, '
          f'{n_points - result.n_failed}/{n_points} succeeded, '
          f'largest joint step between points {np.max(steps):.4f} rad, '
          f'total starts {sum(p.n_starts for p in result)}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--repeats', type=int, default=15)
    parser.add_argument('--random', type=int, default=200)
    parser.add_argument('--fd-random', type=int, default=30,
                        help='random targets for the (slow) FD multi-start baseline')
    args = parser.parse_args()
    arm = PlanarArm([0.1] * 4)
    bench_tables(arm, args.repeats)
    bench_random(arm, args.random, args.fd_random)
    bench_trajectory(arm)


if __name__ == '__main__':
    main()
