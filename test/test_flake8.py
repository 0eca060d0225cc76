"""ament_flake8 (Jazzy configuration) over the package, its tests, bench and launch files."""

import os

from ament_flake8.main import main_with_errors
import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


@pytest.mark.linter
def test_flake8():
    """No flake8 errors."""
    paths = [os.path.join(ROOT, p)
             for p in ('ilc_ros', 'test', 'bench', 'launch', 'scripts', 'setup.py')]
    rc, errors = main_with_errors(argv=['--config', os.path.join(ROOT, 'test', 'flake8.ini'),
                                        *paths])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
