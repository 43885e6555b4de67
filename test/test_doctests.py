"""The Examples in the core's docstrings run, and give what they show."""

import doctest

import pytest
from quat_tools.core import _algebra, _convert, _interp, _rpy, _streams, _tracker


@pytest.mark.parametrize('module', [_algebra, _convert, _interp, _rpy, _streams, _tracker],
                         ids=lambda m: m.__name__)
def test_the_examples_in_the_docstrings(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
