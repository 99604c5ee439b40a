"""
The README's by-hand commands run as written on a fresh clone (issue 16: model_path:=models).

The command block under "To run the pieces by hand" is read from the README, each command is
started as a user starts it (from the repository root, with this venv's executables) and must
reach its ready line; vsa_shape must answer. Only the simulator's link folder and the model
directory are moved into the test's temporary folder.
"""

import os
from pathlib import Path
import re
import shlex
import signal
import subprocess
import threading

import pytest
from vsa_test_support import wait_for

REPO = Path(__file__).resolve().parents[2]
#: What each long-running executable prints once it is up (a new command needs an entry here).
READY = {
    'vsa_sim': 'boards [1, 2, 3, 4] on',
    'qbmove_driver': 'active: publishing joint_states',
    'lwpr_controller': 'controlling',
    'stiffness_shaper': 'stiffness_shaper ready',
}
#: Commands that run to completion instead.
FINISHING = {'vsa_shape'}


def readme_commands():
    """Return the commands of the README's by-hand block, continuation lines joined."""
    text = (REPO / 'README.md').read_text()
    start = text.index('To run the pieces by hand')
    block = re.search(r'```bash\n(.*?)```', text[start:], re.S).group(1)
    commands = []
    for line in block.replace('\\\n', ' ').splitlines():
        words = shlex.split(line, comments=True)
        if words:
            commands.append(words)
    return commands


class Reader(threading.Thread):
    """Collect a process's output lines."""

    def __init__(self, process):
        super().__init__(daemon=True)
        self.process = process
        self.lines = []

    def run(self):
        for line in self.process.stdout:
            self.lines.append(line)

    def text(self):
        return ''.join(self.lines)


@pytest.mark.slow
def test_the_by_hand_commands_of_the_readme_reach_ready(executable, ros_env, tmp_path):
    commands = readme_commands()
    assert [c[0] for c in commands] == [*READY, 'vsa_shape']
    models = tmp_path / 'models'
    started = []
    try:
        for words in commands:
            words = [w.replace('/tmp/vsa_sim', str(tmp_path / 'vsa_sim'))
                     .replace('model_path:=models/', f'model_path:={models}{os.sep}')
                     for w in words]
            name = words[0]
            process = subprocess.Popen([executable(name), *words[1:]], cwd=REPO, env=ros_env,
                                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                       text=True, start_new_session=True)
            if name in FINISHING:
                out, _ = process.communicate(timeout=60)
                assert process.returncode == 0, out
                assert 'success' in out.lower(), out
                continue
            reader = Reader(process)
            reader.start()
            started.append((name, process, reader))
            ready = wait_for(lambda: READY[name] in reader.text() or process.poll() is not None,
                             timeout=60.0, period=0.1)
            assert process.poll() is None, f'{name} stopped:\n{reader.text()}'
            assert ready, f'{name} never ready:\n{reader.text()}'
    finally:
        for name, process, _ in reversed(started):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        for name, process, reader in started:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
            reader.join(timeout=5)
    for name, process, reader in started:
        assert process.returncode == 0, f'{name} exit {process.returncode}:\n{reader.text()}'
