"""ament_pep257 over the package (docstring conventions)."""

import os

from ament_pep257.main import main
import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


@pytest.mark.linter
def test_pep257():
    """No pep257 errors in the package and its tests."""
    rc = main(argv=[os.path.join(ROOT, 'ilc_ros'), os.path.join(ROOT, 'test'), '--add-ignore',
                    'D213', 'D413'])
    assert rc == 0, 'Found code style errors / warnings'
