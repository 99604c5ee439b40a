"""
System test: `vsa_demo --quick` run as a user runs it, end to end over real DDS.

The demo is started as a subprocess (the console script of this environment, with this source
tree first on PYTHONPATH so the code under test is the tree's). Its figures are read from the
summary JSON it writes, never parsed from the printed table. The bounds are issue 7's: the
estimated K_c within 10 % of the simulator's true K_c; with the full-matrix option the true K_c
within 10 % of the commanded one and the ellipse orientation error below the article's 2.8 %.
The relative errors are recomputed here from the matrices in the summary, so the test does not
take the demo's own arithmetic on trust.
"""

import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys

from matplotlib import image as mpimg
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
# The demo must finish in < 3 min on an idle 2-core machine (about 2 min measured); a loaded CI
# gets more than twice that. Most of the run is paced in real time (training patterns, settling,
# perturbation), so load stretches it less than it stretches CPU-bound work.
DEMO_TIMEOUT = 420.0
#: After a timeout: how long the demo gets to stop its nodes on SIGINT before SIGKILL [s].
DEMO_STOP_GRACE = 30.0


def _demo_executable() -> list[str]:
    script = Path(sys.executable).parent / 'vsa_demo'
    if script.is_file():
        return [str(script)]
    return [sys.executable, '-m', 'vsa_ros.tools.demo']


def _relative(reference, matrix):
    reference = np.asarray(reference, dtype=float)
    return float(np.linalg.norm(np.asarray(matrix, dtype=float) - reference)
                 / np.linalg.norm(reference))


def _major_axis_angle_deg(matrix):
    values, vectors = np.linalg.eigh(np.asarray(matrix, dtype=float))
    major = vectors[:, np.argmax(values)]
    return math.degrees(math.atan2(major[1], major[0]))


def _orientation_error_deg(reference, matrix):
    difference = abs(_major_axis_angle_deg(matrix) - _major_axis_angle_deg(reference)) % 180.0
    return min(difference, 180.0 - difference)


def _pids_in_groups(groups):
    """Return live processes (pid, pgid) whose process group is one of `groups`."""
    found = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat', encoding='utf-8') as stat:
                fields = stat.read().rsplit(')', 1)[1].split()
        except OSError:
            continue
        # After the command: state, ppid, pgrp, ...; zombies are already gone for good.
        if int(fields[2]) in groups and fields[0] != 'Z':
            found.append((int(entry), int(fields[2])))
    return found


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    """Run the quick demo once; yield (completed process, summary dict, output dir)."""
    output = tmp_path_factory.mktemp('demo') / 'out'
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), *filter(None, [env.get('PYTHONPATH')])])
    process = subprocess.Popen(
        [*_demo_executable(), '--quick', '--output', str(output)], cwd=str(ROOT), env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        stdout, _ = process.communicate(timeout=DEMO_TIMEOUT)
    except subprocess.TimeoutExpired:
        # SIGINT first: the demo then stops its nodes (each in a process group of its own, which
        # a SIGKILL of the demo alone would leave running) and writes its summary.
        process.send_signal(signal.SIGINT)
        try:
            stdout, _ = process.communicate(timeout=DEMO_STOP_GRACE)
        except subprocess.TimeoutExpired:
            process.kill()
            stdout, _ = process.communicate()
        pytest.fail(f'vsa_demo --quick did not finish within {DEMO_TIMEOUT:.0f} s:\n'
                    f'{stdout[-6000:]}')
    completed = subprocess.CompletedProcess(process.args, process.returncode, stdout)
    summary_path = output / 'summary.json'
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    yield completed, summary, output


# exclusive: the demo times a whole pipeline of processes, so it runs alone after the rest.
pytestmark = [pytest.mark.slow, pytest.mark.exclusive,
              pytest.mark.timeout(DEMO_TIMEOUT + DEMO_STOP_GRACE + 60)]


def test_demo_exits_zero_and_writes_a_summary(demo_run):
    completed, summary, _ = demo_run
    assert completed.returncode == 0, completed.stdout[-6000:]
    assert summary.get('ok') is True, json.dumps(summary, indent=1)[:4000]
    assert summary.get('failed_step') is None
    assert summary['duration_s'] < 180.0 * 2  # < 3 min on an idle 2-core machine; CI margin


def test_training_over_ros_taught_every_joints_model(demo_run):
    completed, summary, _ = demo_run
    # Issue 17: the controller, trained over DDS through the driver, saved models that learned:
    # samples and at least one receptive field per output for every joint, as the demo prints.
    assert summary['trained'] is True
    learned = summary['learned']
    assert sorted(learned) == ['qbmove1', 'qbmove2', 'qbmove3', 'qbmove4']
    # The quick run trains less (30 deg steps, patterns 1-2): every observer collects rest
    # samples, and most models learn (the full run: 2950-3590 samples on every joint).
    taught = [name for name, model in learned.items()
              if model['samples'] >= 40 and min(model['receptive_fields']) >= 1]
    assert len(taught) >= 3, learned
    for name, model in learned.items():
        assert model['observer_samples'] >= 200, (name, model)
        assert f'model of {name}: learned from {model["samples"]} samples' in completed.stdout
    # Steps were held until the joints rested (RestPacer), not for a fixed time.
    assert summary['training_steps']['rested'] > 0


def test_estimated_stiffness_within_10_percent_of_the_true_one(demo_run):
    _, summary, _ = demo_run
    for name in ('diagonal', 'full_matrix'):
        case = summary['cases'][name]
        error = _relative(case['true'], case['estimated'])
        assert error <= 0.10, f'{name}: estimated {case["estimated"]} vs true {case["true"]}'


def test_full_matrix_true_stiffness_within_10_percent_and_orientation_below_article(demo_run):
    _, summary, _ = demo_run
    case = summary['cases']['full_matrix']
    assert case['full_matrix'] is True
    commanded = np.asarray(case['commanded'])
    # The full-matrix option shapes k12 towards 0: the commanded matrix is nearly diagonal.
    assert abs(commanded[0, 1]) <= 0.05 * max(commanded[0, 0], commanded[1, 1])
    assert _relative(commanded, case['true']) <= 0.10
    # The article's 2.8 % is the major-axis angle between commanded and estimated over 180 deg.
    assert _orientation_error_deg(commanded, case['estimated']) / 180.0 * 100.0 < 2.8
    assert case['solve_time'] > 0.0


def test_the_table_is_printed_with_both_objectives(demo_run):
    completed, _, _ = demo_run
    for label in ('diagonal objective (article)', 'full matrix (k12 -> 0)', 'true K_c',
                  'estimated K_c', 'commanded K_c', 'orientation error', 'solve time'):
        assert label in completed.stdout


def test_every_figure_is_a_valid_png(demo_run):
    _, summary, output = demo_run
    figures = summary['figures']
    assert set(figures) >= {'fig5', 'fig6', 'fig10', 'fig11'}
    for name, path in figures.items():
        path = Path(path)
        assert path.parent == output, f'{name} written outside the output folder: {path}'
        assert path.read_bytes()[:8] == PNG_SIGNATURE, name
        pixels = mpimg.imread(path)
        assert pixels.ndim == 3 and pixels.shape[0] >= 200 and pixels.shape[1] >= 200, name
        # Not a blank canvas: a figure has lines and text.
        assert float(np.std(pixels[..., :3])) > 0.01, name


def test_no_child_process_is_left(demo_run):
    completed, summary, _ = demo_run
    assert summary['leftover_processes'] == []
    codes = summary['exit_codes']
    assert set(codes) >= {'vsa_sim', 'qbmove_driver', 'lwpr_controller', 'stiffness_shaper',
                          'stiffness_estimator'}
    # Every node exits 0 on SIGINT (the Jazzy main() pattern); a SIGKILLed one would not.
    assert all(code == 0 for code in codes.values()), codes
    # Every child led its own process group (pgid = its pid): none of those groups lives on.
    logs = Path(summary['output']) / 'logs'
    assert logs.is_dir()
    groups = set(summary.get('child_pids', {}).values())
    assert groups, "the summary lists the children's process ids"
    assert _pids_in_groups(groups) == []
