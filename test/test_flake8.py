"""ament_flake8 (Jazzy configuration) over the package, its tests, bench and launch files."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))

# flake8 checks files in a multiprocessing pool, forked from the calling process. Forked from this
# pytest process (by then full of rclpy and executor threads) a worker can inherit a lock held by
# another thread and hang until the test times out (seen twice here); a fresh interpreter forks
# from a process with one thread.
_RUN = ('import sys\n'
        'from ament_flake8.main import main_with_errors\n'
        'rc, errors = main_with_errors(argv=sys.argv[1:])\n'
        "print('\\n'.join(errors), file=sys.stderr)\n"
        'sys.exit(rc)\n')


@pytest.mark.linter
def test_flake8():
    """No flake8 errors."""
    paths = [os.path.join(ROOT, p)
             for p in ('ilc_ros', 'test', 'bench', 'launch', 'scripts', 'setup.py')]
    out = subprocess.run([sys.executable, '-c', _RUN, '--config',
                          os.path.join(ROOT, 'test', 'flake8.ini'), *paths],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, f'flake8 found code style errors / warnings:\n{out.stderr}'
