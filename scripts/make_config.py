"""Write config/<system>.yaml from the system's parameter tables (the one source of settings).

    python scripts/make_config.py [SYSTEM ...]      (default: every registered system)

Each line carries the parameter's description as a comment. test/test_registry.py checks that
every YAML in config/ equals its tables' defaults, so run this after changing a table.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ilc_ros.systems import get, names  # noqa: E402


def config_text(name):
    """Return the YAML text of one system's config file."""
    return get(name).config_text()


def main(argv=None):
    """Write the files; print their paths."""
    if argv and argv[0] in ('-h', '--help'):
        print(__doc__)
        return 0
    wanted = argv if argv else names()
    unknown = [n for n in wanted if n not in names()]
    if unknown:
        print(f'make_config: unknown system(s) {unknown}; the systems are {list(names())}',
              file=sys.stderr)
        return 2
    for name in wanted:
        text = config_text(name)          # before opening: an error leaves the file as it was
        path = os.path.join(ROOT, 'config', f'{name}.yaml')
        with open(path, 'w', encoding='utf-8') as f:
            f.write(text)
        print(path)
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1:]))
