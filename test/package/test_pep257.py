"""Docstring style: the ament pep257 configuration over the whole package."""

from ament_pep257.main import main
import pytest


@pytest.mark.lint
def test_pep257():
    rc = main(argv=['lpv_ident', 'test', 'bench', 'launch'])
    assert rc == 0, 'Found code style errors / warnings'
