"""
Per-cycle cost of lwpr_controller's maths for four joints, against the driver's cycle period.

One controller cycle per joint is what the node does on each joint_states message and each
reference: ``ObservedJoint.step`` (quasi-static gate, stiffness observer, LWPR update when the
sample is quasi-static) and ``JointLearner.predict`` (static inverse + LWPR residual). The models
are first trained on the training patterns of a simulated asymmetric board so their receptive
fields are as many as in use. Three cases are timed over the same samples, in the same run:

- predict only (learning off),
- predict + step, moving joint (gate closed: observer update only),
- predict + step, quasi-static joint (every sample learned: the worst case).

The machine is shared and noisy, so figures are medians of several repeats; compare them with
the driver's period (``config/qbmove_driver.param.yaml``: 100 Hz, 10 ms).  Beside every repeat
it times the speed probe of bench/lwpr_bench.py (one numpy multiply of 7 floats; 0.35 us on the
machine of issue 12's targets) and prints each figure also scaled by 0.35 us / probe.  Times
are CPU time of this process (time.process_time), as in lwpr_bench.py: wall time on the shared
2 cores includes the time spent descheduled, which neither the probe nor a cycle controls.

Run: ``.venv/bin/python bench/controller_bench.py [--repeats 5] [--cycles 300]``
"""

import argparse
import math
from pathlib import Path
import statistics
import sys
import time

import numpy as np

# The sources beside this file, not the copy installed in the venv (as lwpr_bench.py).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vsa_ros.core.joint_learner import GateConfig, JointLearner, ObservedJoint  # noqa: E402
from vsa_ros.core.qbmove_model import SpringParameters  # noqa: E402
from vsa_ros.core.stiffness_observer import (  # noqa: E402
    StiffnessObserver, StiffnessObserverConfig)
from vsa_ros.core.training_patterns import training_sequence  # noqa: E402
from vsa_ros.sim.qbmove_physics import (  # noqa: E402
    QbmovePhysics, QbmovePhysicsParams)

N_JOINTS = 4
PROBE_REFERENCE_US = 0.35   # the speed probe on the machine of issue 12's targets
DRIVER_RATE = 100.0  # Hz, qbmove_driver's default


def trained_joints():
    """Return four ObservedJoints trained on one pass of the patterns of an asymmetric board."""
    board = QbmovePhysics(QbmovePhysicsParams(
        springs=(SpringParameters(), SpringParameters().scaled(k_factor=1.15))), seed=0)
    board.motors_enabled = True
    sequence = training_sequence(step_duration=0.4, step_deg=10.0)
    rows = []
    t = 0.0
    while t < sequence.end_time:
        q1, q2 = sequence.reference_at(t)
        board.set_motor_references(float(q1), float(q2))
        board.step(0.01)
        t += 0.01
        q, i = board.motor_positions, board.motor_currents
        rows.append((t, q[0], q[1], board.shaft_position, i[0], i[1]))
    joints = []
    for _ in range(N_JOINTS):
        joint = ObservedJoint(JointLearner(), StiffnessObserver(
            StiffnessObserverConfig(torque_constant=1 / 1.5)))
        for _ in range(2):
            for row in rows:
                joint.step(*row)
        joints.append(joint)
    return joints, rows[-1][0]


def time_cycles(joints, cycles, t0, moving, learn, step=True):
    """Return the mean CPU time [s] of one cycle of all joints (time.process_time)."""
    for joint in joints:
        joint.learner.learning_enabled = learn
        # Worst case: every quasi-static sample learned (no cap per rest period, and also while
        # the observer, which sees constant currents here, no longer counts as identified).
        joint.learner.max_samples_per_rest = 0
        joint.require_identified = False
        joint.learner.gate = type(joint.learner.gate)(GateConfig(min_duration=0.0,
                                                                 velocity_window=0.02))
    learned = [j.learner.stats.learned for j in joints]
    start = time.process_time()
    for k in range(cycles):
        t = t0 + 0.01 * (k + 1)
        x = 0.3 + (0.2 * math.sin(k * 0.05) if moving else 0.0)
        for joint in joints:
            joint.learner.predict(x, 4.0)
            if step:
                joint.step(t, x + 0.3, x - 0.3, x, -0.03, 0.03)
    elapsed = (time.process_time() - start) / cycles
    learned = sum(j.learner.stats.learned for j in joints) - sum(learned)
    return elapsed, learned / (cycles * len(joints))


def probe_us(count=5000):
    """Return the mean CPU time [us] of one numpy multiply of 7 floats (the speed probe)."""
    z = np.ones(7)
    start = time.process_time()
    for _ in range(count):
        z * z
    return (time.process_time() - start) / count * 1e6


def main():
    """Print the per-cycle figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--cycles', type=int, default=300)
    args = parser.parse_args()
    build = time.perf_counter()
    joints, t_end = trained_joints()
    print(f'trained {N_JOINTS} joints in {time.perf_counter() - build:.1f} s; receptive fields '
          f'per joint {[j.learner.num_rfs for j in joints]}')
    period = 1.0 / DRIVER_RATE
    cases = [('predict only', False, False, False), ('predict + step, moving', True, True, True),
             ('predict + step, quasi-static (learning)', False, True, True)]
    t0 = t_end + 10.0
    results = {}
    fractions = {}
    probes = {}
    for name, moving, learn, step in cases:
        samples = []
        for _ in range(args.repeats):
            probes.setdefault(name, []).append(probe_us())
            elapsed, fraction = time_cycles(joints, args.cycles, t0, moving, learn, step)
            samples.append(elapsed)
            fractions[name] = fraction
            t0 += 0.01 * args.cycles + 1.0
        results[name] = samples
    print(f'per cycle, {N_JOINTS} joints (median of {args.repeats} x {args.cycles} cycles; '
          f'driver period {period * 1e3:.1f} ms at {DRIVER_RATE:g} Hz)')
    for name, samples in results.items():
        median = statistics.median(samples)
        probe = statistics.median(probes[name])
        print(f'  {name:42s} {median * 1e3:7.3f} ms  ({median / period * 100:5.1f} % of the '
              f'period; min {min(samples) * 1e3:.3f}, max {max(samples) * 1e3:.3f} ms; '
              f'{fractions[name] * 100:.0f} % of samples learned; probe {probe:.2f} us, at '
              f'0.35 {median * PROBE_REFERENCE_US / probe * 1e3:.3f} ms)')
    print(f'  receptive fields after the run: {[j.learner.num_rfs for j in joints]}; '
          f'learned per joint {[j.learner.stats.learned for j in joints]}')
    learning = 'predict + step, quasi-static (learning)'
    worst = statistics.median(results[learning])
    print(f'max sustainable rate with learning on all {N_JOINTS} joints: {1 / worst:.0f} Hz '
          f'(one core); target (issue 12): <= 0.5 ms per cycle')
    return np.isfinite(worst)


if __name__ == '__main__':
    main()
