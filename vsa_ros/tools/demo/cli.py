"""`vsa_demo`'s command line: options, the DDS domain, and `main`, which runs and reports."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any, Mapping, Sequence

import numpy as np

from vsa_ros.core.atomic_file import write_text_atomically
from vsa_ros.tools.demo.actuator_experiment import run_actuator_experiment
from vsa_ros.tools.demo.client import DemoClient
from vsa_ros.tools.demo.pipeline import Pipeline
from vsa_ros.tools.demo.processes import child_environment, ProcessSupervisor, SharedMemoryJanitor
from vsa_ros.tools.demo.report import (acceptance, CaseResult, format_table, json_default,
                                       pipeline_figures)
from vsa_ros.tools.demo.settings import (ARTICLE_TARGET_STIFFNESS, DemoError, EXIT_CHECK_FAILED,
                                         EXIT_OK, EXIT_STEP_FAILED, JOINT_NAMES, say, Settings,
                                         TARGET_POSITION)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='vsa_demo',
        description='Run the whole vsa_ros pipeline on simulated qbmoves: learning, Cartesian '
                    'stiffness shaping, perturbation and estimation; print a table, write '
                    'figures and summary.json.')
    parser.add_argument('--output', default='out/demo', help='output folder (default %(default)s)')
    parser.add_argument('--quick', action='store_true',
                        help='shortened run (shorter perturbation, quicker figures)')
    parser.add_argument('--model-dir', default=None,
                        help='folder of the LWPR model; trained when it holds none '
                             '(default: a temporary folder, removed at the end)')
    parser.add_argument('--keep-model', action='store_true',
                        help='keep the trained model (in <output>/model without --model-dir)')
    parser.add_argument('--seed', type=int, default=1, help='seed of the simulation (default 1)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='DDS domain of the demo (default: ROS_DOMAIN_ID if set, else one '
                        'picked from the process id)')
    # Internal: the demo runs the Fig. 5/6 experiment in a child process of its own, so it
    # overlaps the start-up and the training of the real-time pipeline.
    parser.add_argument('--actuator-experiment', metavar='JSON', default=None,
                        help=argparse.SUPPRESS)
    return parser


def pick_domain_id() -> int:
    # Domains 0-101 are the test suite's; 120-229 keeps clear of them and of the ports' limit.
    return 120 + os.getpid() % 110


def demo_domain_id(requested: int | None, environ: Mapping[str, str]) -> int:
    """
    Return the demo's DDS domain: --domain-id, else the user's ROS_DOMAIN_ID, else one picked.

    Honouring ROS_DOMAIN_ID lets a user watch the demo with their own tools (RViz, ros2 topic).

    Raises
    ------
    ValueError
        If ROS_DOMAIN_ID is set but not an integer in 0..232.

    """
    if requested is not None:
        return requested
    value = environ.get('ROS_DOMAIN_ID', '').strip()
    if not value:
        return pick_domain_id()
    if not value.isdigit() or not 0 <= int(value) <= 232:
        raise ValueError(f'ROS_DOMAIN_ID must be an integer in 0..232, got {value!r}')
    return int(value)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo; return the exit status (0 ok, 1 a figure missed a bound, 2 a step failed)."""
    args = build_parser().parse_args(argv)
    if args.actuator_experiment is not None:
        return run_actuator_experiment(args)
    try:
        domain_id = demo_domain_id(args.domain_id, os.environ)
    except ValueError as error:
        print(f'vsa_demo: {error}', file=sys.stderr)
        return 2
    started = time.monotonic()
    output = Path(args.output).resolve()
    log_dir = output / 'logs'
    log_dir.mkdir(parents=True, exist_ok=True)
    temporary_model = None
    if args.model_dir is not None:
        model_dir = Path(args.model_dir).resolve()
    elif args.keep_model:
        model_dir = output / 'model'
    else:
        temporary_model = Path(tempfile.mkdtemp(prefix='vsa_demo_model_'))
        model_dir = temporary_model
    model_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {'ok': False, 'failed_step': None, 'error': None,
                               'quick': bool(args.quick), 'seed': args.seed,
                               'domain_id': domain_id, 'output': str(output)}
    exit_code = EXIT_STEP_FAILED
    settings = Settings.make(args.quick, args.seed)
    supervisor = janitor = client = pipeline = None
    cases: list[CaseResult] = []
    try:
        env = child_environment(log_dir, domain_id)
        # The demo's own participant needs the same discovery settings as its children.
        for key in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                    'ROS_DOMAIN_ID', 'ROS_LOG_DIR'):
            os.environ[key] = env[key]
        os.environ.pop('ROS_LOCALHOST_ONLY', None)
        say(f'output {output}, DDS domain {domain_id}, logs in {log_dir}')
        janitor = SharedMemoryJanitor()
        janitor.snapshot()
        supervisor = ProcessSupervisor(env, log_dir)
        actuator_json = log_dir / 'actuator_experiment.json'
        actuator_json.unlink(missing_ok=True)
        actuator = supervisor.start_module(
            'actuator_experiment', 'vsa_ros.tools.demo',
            ['--actuator-experiment', str(actuator_json), '--output', str(output),
             '--seed', str(args.seed), *(['--quick'] if args.quick else [])])
        client = DemoClient(domain_id)
        pipeline = Pipeline(settings, supervisor, client, output, model_dir)
        target = np.diag(ARTICLE_TARGET_STIFFNESS)
        cases = [CaseResult('diagonal', 'diagonal objective (article)', False, target,
                            TARGET_POSITION),
                 CaseResult('full_matrix', 'full matrix (k12 -> 0)', True, target,
                            TARGET_POSITION)]

        def wait_for_actuator() -> None:
            try:
                actuator.process.wait(settings.actuator_timeout)
            except subprocess.TimeoutExpired:
                raise DemoError('actuator experiment (Fig. 5, 6)', f'not finished within '
                                f'{settings.actuator_timeout:.0f} s; see {actuator.log_path}')

        pipeline.execute(cases, before_cases=wait_for_actuator)
        figures = pipeline_figures(output, cases, pipeline.arm_runs)
        summary['arm_tracking'] = {
            label: {'position_rms': run['position_rms'], 'stiffness_rms': run['stiffness_rms'],
                    'samples': len(run['time']), 'controller_lag': run['controller_lag']}
            for label, run in pipeline.arm_runs.items()}
        summary['arm_tracking']['source'] = (
            "the four-board arm over ROS: vsa_sim's boards behind the driver, the trained "
            'lwpr_controller and then a static one (no model, nominal springs), each fed the '
            "slow reference on every joint; scored with vsa_sim's true_joint_state")
        if actuator.process.returncode != 0 or not actuator_json.is_file():
            raise DemoError('actuator experiment (Fig. 5, 6)', f'exited with status '
                            f'{actuator.process.returncode}; end of {actuator.log_path}:\n'
                            f'{actuator.log_tail()}')
        summary['actuator_experiment'] = json.loads(actuator_json.read_text(encoding='utf-8'))
        figures.update(summary['actuator_experiment']['figures'])
        summary['figures'] = {key: figures[key] for key in sorted(figures)}
        exit_code = EXIT_OK
    except DemoError as error:
        summary['failed_step'] = error.step
        summary['error'] = error.detail
        say(f'FAILED at step "{error.step}": {error.detail}')
    except KeyboardInterrupt:
        summary['failed_step'] = 'interrupted'
        summary['error'] = 'interrupted by the user'
        say('interrupted: stopping the nodes')
        exit_code = 130
    finally:
        if client is not None:
            client.close()
        leftovers = supervisor.stop_all() if supervisor is not None else []
        removed = janitor.clean() if janitor is not None else []
        summary['exit_codes'] = supervisor.exit_codes() if supervisor is not None else {}
        summary['child_pids'] = ({c.name: c.process.pid for c in supervisor.children}
                                 if supervisor is not None else {})
        summary['leftover_processes'] = leftovers
        summary['removed_shm_segments'] = removed
        if leftovers:
            say(f'WARNING: processes left running: {", ".join(leftovers)}')
        if removed:
            say(f'removed {len(removed)} shared-memory segments left by killed children')
    if pipeline is not None:
        summary['steps'] = pipeline.step_times
        summary['notes'] = pipeline.notes
        summary['trained'] = pipeline.trained
        summary['learned'] = pipeline.learned
        summary['training_steps'] = pipeline.training_steps
    if exit_code == EXIT_OK:
        print()
        print(format_table(cases))
        checks = acceptance(cases)
        summary['checks'] = checks
        summary['cases'] = {case.name: case.to_json() for case in cases}
        for label, run in pipeline.arm_runs.items():
            lag = run['controller_lag']
            print(f'Fig. 5 over ROS, {label:>8}: position RMS '
                  f'{", ".join(f"{1e3 * v:.1f}" for v in run["position_rms"])} mrad, stiffness '
                  f'RMS {", ".join(f"{v:.2f}" for v in run["stiffness_rms"])} N*m/rad '
                  f'({", ".join(JOINT_NAMES)}); controller lag median '
                  f'{1e3 * lag[0]:.0f} ms, 95 % {1e3 * lag[1]:.0f} ms')
        print('Fig. 5 (fig5), Fig. 10, Fig. 11 and the table come from the nodes over DDS; '
              'fig5_actuator and Fig. 6 from a separate run on one simulated qbmove (its physics '
              "model, no firmware, serial link or ROS) with the controller's learning code "
              '(ObservedJoint: observer, gate, LWPR), faster than real time.')
        for name, path in summary.get('figures', {}).items():
            print(f'  {name}: {path}')
        for note in pipeline.notes if pipeline is not None else []:
            say(f'note: {note}')
        for check in checks:
            value = check['value']
            shown = f'{value:.4g}' if isinstance(value, float) else str(value)
            say(f'{"PASS" if check["passed"] else "FAIL"} {check["name"]}: {shown} '
                f'(bound {check["bound"]})')
        summary['ok'] = all(check['passed'] for check in checks)
        exit_code = EXIT_OK if summary['ok'] else EXIT_CHECK_FAILED
    summary['duration_s'] = time.monotonic() - started
    write_text_atomically(output / 'summary.json',
                          json.dumps(summary, indent=2, default=json_default))
    if temporary_model is not None:
        shutil.rmtree(temporary_model, ignore_errors=True)
    say(f'finished in {summary["duration_s"]:.1f} s, exit status {exit_code}; summary in '
        f'{output / "summary.json"}')
    return exit_code
