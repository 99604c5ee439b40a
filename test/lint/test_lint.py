"""House style made mechanical (style.md): ament's flake8 settings and ament_pep257."""

from pathlib import Path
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
    done = run([str(BIN / 'ament_pep257'), *CHECKED[:-1]])
    assert done.returncode == 0, '\n'.join(
        line for line in (done.stdout + done.stderr).splitlines()
        if not line.startswith('checking '))
