"""Fixtures: one rclpy context per test session; nodes and clients cleaned up by fixtures."""

import os
from pathlib import Path

from hypothesis import settings as hypothesis_settings
import pytest

# Every ROS process of the suite stays on loopback, in the run's own domain.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '73')

# Hypothesis: derandomized by default, so that a green run is reproducible (the same
# examples every run, no example database); HYPOTHESIS_PROFILE=deep for a fresh random
# search each run, with the example database, on a developer's machine.
hypothesis_settings.register_profile('ci', derandomize=True, database=None)
hypothesis_settings.register_profile('deep', derandomize=False)
hypothesis_settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci'))

ROS_MODULE = 'pytestmark = pytest.mark.ros'


def pytest_ignore_collect(collection_path, config):
    """
    With ``-m "not ros"``, do not import the modules whose every test is a ROS test.

    Deselecting them by their marker would import them first, and on a machine without
    rclpy (the core and the bag tools need none) that import fails.
    """
    if 'not ros' not in config.getoption('markexpr') or collection_path.suffix != '.py':
        return None
    return ROS_MODULE in Path(collection_path).read_text() or None


@pytest.fixture(scope='session')
def ros_context():
    """Return an initialized rclpy context for the test process."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def start_node():
    """Return a factory starting attitude_node processes; all are stopped afterwards."""
    from ros_harness import NodeProcess, unique_namespace
    started = []

    def start(params=None, extra_args=(), namespace=None, ready=True, executable=None):
        node = NodeProcess(namespace or unique_namespace(), params, extra_args, executable)
        started.append(node)
        if ready:
            node.wait_for_log('ready:')
        return node

    yield start
    for node in started:
        node.kill()


@pytest.fixture
def make_client(ros_context):
    """Return a factory of test clients (rclpy nodes in this process), destroyed afterwards."""
    from ros_harness import Client
    made = []

    def make(namespace, **kwargs):
        client = Client(ros_context, namespace, **kwargs)
        made.append(client)
        return client

    yield make
    for client in made:
        client.destroy()


# The core's batch kernels have two backends (quat_tools.core._backend): these modules run
# under each, the compiled one for every size (rows=0), as scipy runs its suite over each
# array backend. Both are required: make install builds the compiled kernels.
BOTH_BACKENDS = ('test_algebra.py', 'test_block_paths.py', 'test_closed_forms.py',
                 'test_convert.py', 'test_extremes.py', 'test_interp.py', 'test_mean.py',
                 'test_properties.py', 'test_rpy_chain.py', 'test_streams.py',
                 'test_ties.py', 'test_tracker.py', 'test_batch.py')


def pytest_generate_tests(metafunc):
    """Give every test of the core's modules a core_backend parameter: numpy, compiled."""
    if Path(str(metafunc.definition.fspath)).name in BOTH_BACKENDS:
        metafunc.fixturenames.append('core_backend')
        metafunc.parametrize('core_backend', ['numpy', 'compiled'], indirect=True)


@pytest.fixture
def core_backend(request):
    """Run the test under one backend of the core's batch kernels."""
    from quat_tools.core import _backend
    with _backend.use(request.param, rows=0):
        yield request.param
