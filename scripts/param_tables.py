"""Print the README's parameter tables from the parameter files in config/ (their one source)."""

from pathlib import Path
import re
import sys

NODES = ['qbmove_driver', 'lwpr_controller', 'stiffness_shaper', 'stiffness_estimator', 'vsa_sim']
ENTRY = re.compile(
    r'^ {4}(?P<off>#\s*)?(?P<name>[a-z_0-9]+):\s*(?P<value>.*?)\s*(#\s*(?P<doc>.*))?$')


def table(node: str) -> str:
    rows = []
    in_parameters = False
    for line in (Path('config') / f'{node}.param.yaml').read_text().splitlines():
        if 'ros__parameters' in line:
            in_parameters = True
            continue
        match = ENTRY.match(line) if in_parameters else None
        if match and not (match['off'] and not match['value']):
            value = '(unset)' if match['off'] else match['value']
            rows.append([match['name'], value, (match['doc'] or '').strip()])
        elif rows and re.match(r'^ {5,}#', line):  # a comment continuing the previous entry
            rows[-1][2] = (rows[-1][2] + ' ' + line.strip().lstrip('#').strip()).strip()
    lines = [f'Parameters (`config/{node}.param.yaml`):', '',
             '| parameter | default | meaning |', '|---|---|---|']
    lines += [f'| `{n}` | `{v}` | {d.replace("|", "/")} |' for n, v, d in rows]
    return '\n'.join(lines)


if __name__ == '__main__':
    for name in sys.argv[1:] or NODES:
        print(table(name), end='\n\n')
