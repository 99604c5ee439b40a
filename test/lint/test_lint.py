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
    # setup.cfg holds the one configuration, the one `flake8 vsa_ros` reads from the root.
    done = run([sys.executable, '-m', 'flake8', '--config', 'setup.cfg', *CHECKED])
    assert done.returncode == 0, done.stdout + done.stderr


def test_flake8_from_the_root_reads_the_same_settings():
    # What a developer types: no --config, flake8 finds setup.cfg in the working directory.
    done = run([sys.executable, '-m', 'flake8', 'vsa_ros'])
    assert done.returncode == 0, done.stdout + done.stderr
    # The file's settings, not flake8's defaults: 99 columns (default 79) and Google import
    # order, where `from pathlib` may precede `import sys` (the default style refuses it).
    source = ('from pathlib import Path\nimport sys\n'
              f"x = '{'a' * 84}'\ny = '{'a' * 95}'\n")
    probe = subprocess.run([sys.executable, '-m', 'flake8', '--stdin-display-name', 'probe.py',
                            '-'], cwd=REPO, input=source, capture_output=True, text=True,
                           timeout=60)
    findings = {tuple(line.split(':')[1:4:2]) for line in probe.stdout.splitlines()
                if line.startswith('probe.py:')}
    long_lines = {row for row, code in findings if code.strip().startswith('E501')}
    assert long_lines == {'4'}, probe.stdout
    assert not any(code.strip().startswith('I1') for _, code in findings), probe.stdout


def test_pep257_with_ament_convention():
    # Beside the interpreter in the venv; on PATH (/opt/ros/jazzy/bin) on apt ROS.
    pep257 = BIN / 'ament_pep257'
    pep257 = str(pep257) if pep257.exists() else shutil.which('ament_pep257')
    assert pep257, 'ament_pep257 is neither beside the interpreter nor on PATH'
    done = run([pep257, *CHECKED[:-1]])
    assert done.returncode == 0, '\n'.join(
        line for line in (done.stdout + done.stderr).splitlines()
        if not line.startswith('checking '))
