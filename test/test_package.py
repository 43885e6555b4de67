"""The package itself: metadata agree, the core stays ROS-free, the layout is ament_python."""

import ast
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

from helpers import without_tf2_msgs
import pytest

ROOT = Path(__file__).resolve().parents[1]


def setup_keywords():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    names = {n.targets[0].id: n.value for n in tree.body
             if isinstance(n, ast.Assign) and isinstance(n.targets[0], ast.Name)}
    call = next(n.value for n in tree.body
                if isinstance(n, ast.Expr) and isinstance(n.value, ast.Call)
                and getattr(n.value.func, 'id', '') == 'setup')
    out = {}
    for kw in call.keywords:
        value = kw.value
        if isinstance(value, ast.Name):
            value = names[value.id]
        try:
            out[kw.arg] = ast.literal_eval(value)
        except ValueError:
            pass
    return out


def test_package_xml_and_setup_py_agree():
    xml = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert xml.get('format') == '3'
    kw = setup_keywords()
    assert kw['name'] == xml.findtext('name') == 'quat_tools'
    assert kw['version'] == xml.findtext('version')
    assert kw['description'] == xml.findtext('description')
    assert kw['license'] == xml.findtext('license')
    maintainer = xml.find('maintainer')
    assert kw['maintainer'] == maintainer.text
    assert kw['maintainer_email'] == maintainer.get('email')
    assert kw['install_requires'] == ['numpy']
    depends = {d.text for d in xml.findall('exec_depend')}
    assert {'rclpy', 'geometry_msgs', 'sensor_msgs', 'std_msgs', 'std_srvs',
            'diagnostic_msgs', 'python3-numpy'} <= depends
    assert xml.find('export/build_type').text == 'ament_python'


def test_version_of_the_module_matches():
    import quat_tools
    assert quat_tools.__version__ == setup_keywords()['version']


def test_ament_python_layout():
    assert (ROOT / 'resource' / 'quat_tools').is_file()
    assert not (ROOT / 'test' / '__init__.py').exists()
    cfg = (ROOT / 'setup.cfg').read_text()
    assert 'install_scripts=$base/lib/quat_tools' in cfg


def test_importing_the_core_loads_numpy_only():
    code = ('import sys; from quat_tools import core; '
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'scipy', 'geometry_msgs', 'std_msgs', 'sensor_msgs', 'rosbags')]; "
            'print(bad)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == '[]'


@pytest.mark.ros       # the build needs the ROS wheels (rosidl); the ROS-free part may lack them
def test_the_tf2_msgs_build_never_replaces_an_installed_one_and_needs_a_compiler(tmp_path):
    script = str(ROOT / 'tools' / 'build_tf2_msgs.py')
    run = subprocess.run([sys.executable, script], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == 'tf2_msgs: importable, not built'
    # where tf2_msgs is missing and there is no compiler: one line, and install goes on
    empty = tmp_path / 'bin'
    empty.mkdir()
    env = {'PYTHONPATH': without_tf2_msgs(tmp_path), 'PATH': str(empty)}
    run = subprocess.run([sys.executable, script], capture_output=True, text=True,
                         timeout=120, env=env)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == ('tf2_msgs: not built, cmake, make, cc, c++ not found on '
                                  'PATH; the /tf features (orientation_type TFMessage, '
                                  'publish_tf) are unavailable')


def package_imports():
    """Return {module: {quat_tools modules it imports, anywhere in it}} of the package."""
    package = ROOT / 'quat_tools'
    graph = {}
    for path in package.rglob('*.py'):
        parts = list(path.relative_to(ROOT).with_suffix('').parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        name = '.'.join(parts)
        base = parts if path.name == '__init__.py' else parts[:-1]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    stem = '.'.join(base[:len(base) - node.level + 1])
                    target = f'{stem}.{node.module}' if node.module else stem
                else:
                    target = node.module or ''
                targets = [target] + [f'{target}.{a.name}' for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            found |= {t for t in targets if t.startswith('quat_tools')}
        graph[name] = found
    modules = set(graph)
    return {m: {t for t in ts if t in modules and t != m} for m, ts in graph.items()}


def import_circles(graph):
    """Return the modules that import themselves through others (packages left out)."""
    packages = {m for m in graph if any(o.startswith(m + '.') for o in graph)}
    edges = {m: graph[m] - packages for m in graph if m not in packages}

    def reaches(start, goal):
        seen, todo = set(), list(edges[start])
        while todo:
            m = todo.pop()
            if m == goal:
                return True
            if m not in seen:
                seen.add(m)
                todo += edges[m]
        return False
    return sorted(m for m in edges if reaches(m, m))


def test_no_import_circle_and_no_private_core_module_outside_the_core():
    graph = package_imports()
    assert 'quat_tools.batch' in graph['quat_tools.bag.processing']     # the walk sees
    assert import_circles({'a': {'b'}, 'b': {'a'}, 'c': set()}) == ['a', 'b']
    assert import_circles(graph) == []
    private = sorted((m, t) for m, ts in graph.items() for t in ts
                     if '.core._' in t and not m.startswith('quat_tools.core'))
    assert private == []


@pytest.mark.parametrize('script', sorted(p.name for p in (ROOT / 'bench').glob('*.py')))
def test_every_benchmark_starts(script):
    # make bench is run by hand, not by the suite: a rename in the package must not
    # leave a benchmark that fails at its imports (bench_core did once)
    run = subprocess.run([sys.executable, str(ROOT / 'bench' / script), '--help'],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    missing_extra = run.returncode == 2 and run.stderr.startswith(
        f'{script[:-3]}: ') and "pip install -e '.[bench]'" in run.stderr
    assert (run.returncode == 0 and 'usage:' in run.stdout) or missing_extra, run.stderr
    assert 'Traceback' not in run.stderr
