"""Code style: the ament flake8 configuration over the whole package."""

from ament_flake8.main import main_with_errors
import pytest


@pytest.mark.lint
def test_flake8():
    rc, errors = main_with_errors(argv=['lpv_ident', 'test', 'bench', 'launch', 'setup.py'])
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
