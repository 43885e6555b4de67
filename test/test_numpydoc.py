"""The numpydoc sections of every docstring in the package parse as what they say they are."""

import importlib
import inspect
import pkgutil

from numpydoc.validate import validate
import pytest
import quat_tools
import quat_tools.bag
import quat_tools.core

pytestmark = pytest.mark.linter

# What a garbled section gives (a parameter list that is prose, parameters out of order
# or unknown, a section numpydoc does not know, sections out of order); the style rules of
# numpydoc that this project does not follow (a See Also or Examples everywhere, the
# closing quotes of pep257) are not asked for
GARBLED = {'PR02', 'PR03', 'PR05', 'PR06', 'PR07', 'PR08', 'PR09', 'PR10', 'GL06', 'GL07',
           'RT02', 'RT05'}
ROS = {'quat_tools.attitude_node', 'quat_tools.ros_types', 'quat_tools.bag.replay',
       'quat_tools.demo'}         # these import rclpy or ROS messages


def documented():
    """Return the dotted names of every function, class and method with a docstring."""
    names = []
    for package in (quat_tools, quat_tools.core, quat_tools.bag):
        for info in pkgutil.iter_modules(package.__path__):
            module_name = f'{package.__name__}.{info.name}'
            if module_name in ROS or info.ispkg:
                continue
            module = importlib.import_module(module_name)
            for name, obj in vars(module).items():
                if getattr(obj, '__module__', None) != module_name or not obj.__doc__:
                    continue
                if inspect.isfunction(obj):
                    names.append(f'{module_name}.{name}')
                elif inspect.isclass(obj):
                    names.append(f'{module_name}.{name}')
                    names += [f'{module_name}.{name}.{m}' for m, v in vars(obj).items()
                              if inspect.isfunction(v) and v.__doc__]
    return names


def test_no_garbled_numpydoc_section():
    names = documented()
    assert len(names) > 300                    # the whole package, not a few modules
    problems = [f'{name}: {code} {message}' for name in names
                for code, message in validate(name)['errors'] if code in GARBLED]
    assert not problems, '\n'.join(problems)
