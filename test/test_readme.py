"""The reference's tables (doc/node.md) agree with the code's: inputs, outputs, parameters."""

import re

from helpers import ROOT
from quat_tools.inputs import INPUTS
from quat_tools.outputs import OUTPUTS
from quat_tools.parameters import PARAMETERS

NODE = (ROOT / 'doc' / 'node.md').read_text()


def table_rows(heading):
    """Return {first-column names: row text} of the Markdown table after a heading line."""
    start = NODE.index(heading)
    rows = {}
    for line in NODE[start:].splitlines()[1:]:
        if rows and not line.startswith('|'):
            break
        if line.startswith('| `'):
            first = line.split('|')[1]
            for name in re.findall(r'`([^`]+)`', first):
                rows[name] = line
    return rows


def short(msgtype):
    package, _, name = msgtype.split('/')
    return f'{package}/{name}'


def test_every_input_and_output_is_in_the_topic_tables_with_its_type():
    inputs = table_rows('| input | type | meaning |')
    assert set(inputs) == set(INPUTS)
    for name, source in INPUTS.items():
        assert short(source.msgtype) in inputs[name], name
    outputs = table_rows('| output | type | content |')
    assert set(outputs) >= {o.topic for o in OUTPUTS}         # by topic: /tf is absolute
    for o in OUTPUTS:
        assert short(o.msgtype) in outputs[o.topic], o.name
        if o.switch:
            assert f'`{o.switch}`' in outputs[o.topic], o.name


def test_every_parameter_is_in_the_parameter_table_with_its_default_and_range():
    rows = table_rows('| name | default | |')
    assert set(rows) - {'use_sim_time'} == {p.name for p in PARAMETERS}
    for p in PARAMETERS:
        row = rows[p.name]
        if p.bounds is not None:
            assert f'in {p.bounds}' in row, p.name
        for choice in p.choices[1:]:
            assert f'`{choice}`' in row, p.name
        if p.read_only:
            assert 'read-only' in row, p.name


def test_the_readme_links_every_reference_file_and_each_exists():
    readme = (ROOT / 'README.md').read_text()
    docs = sorted(p.name for p in (ROOT / 'doc').glob('*.md'))
    assert docs == ['core.md', 'node.md', 'tool.md']
    for name in docs:
        assert f'](doc/{name})' in readme, name
        assert '](../README.md)' in (ROOT / 'doc' / name).read_text(), name
    for name in re.findall(r'\]\(([A-Za-z_/]+\.md)\)', readme):
        assert (ROOT / name).is_file(), name
