"""House style made mechanical (style.md): ament's flake8 settings and ament_pep257."""

from pathlib import Path
import shutil
import subprocess
import sys

REPO = Path(__file__).resolve().parents[2]
CHECKED = ['vsa_ros', 'test', 'bench', 'launch', 'scripts', 'setup.py']
BIN = Path(sys.executable).parent


def run(command):
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=300)


def test_flake8_with_ament_settings():
    done = run([sys.executable, '-m', 'flake8', '--config', 'test/lint/flake8.ini', *CHECKED])
    assert done.returncode == 0, done.stdout + done.stderr


def test_pep257_with_ament_convention():
    # Beside the interpreter in the venv; on PATH (/opt/ros/jazzy/bin) on apt ROS.
    pep257 = BIN / 'ament_pep257'
    pep257 = str(pep257) if pep257.exists() else shutil.which('ament_pep257')
    assert pep257, 'ament_pep257 is neither beside the interpreter nor on PATH'
    done = run([pep257, *CHECKED[:-1]])
    assert done.returncode == 0, '\n'.join(
        line for line in (done.stdout + done.stderr).splitlines()
        if not line.startswith('checking '))
