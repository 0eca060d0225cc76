"""The layering: ROS stays in the glue, and systems use each other only through their faces."""

import ast
import importlib
import json
import os
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Modules that may import rclpy: the ROS glue, the command-line tools and each system's nodes.
ROS_ALLOWED = ('ilc_ros.ros', 'ilc_ros.cli', 'ilc_ros.systems.*.nodes')


def _may_use_ros(module):
    parts = module.split('.')
    for pattern in ROS_ALLOWED:
        want = pattern.split('.')
        if len(parts) >= len(want) and all(w in ('*', p) for w, p in zip(want, parts)):
            return True
    return False


def walk_modules():
    """Every module of the package, found by walking its folders (no hand-kept list)."""
    out = []
    for path in sorted((ROOT / 'ilc_ros').rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out.append('.'.join(parts))
    return out


MODULES = [m for m in walk_modules() if not _may_use_ros(m)]
# Top-level packages that only a ROS client (or its generated messages) would bring in.
ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'rosidl_parser', 'rpyutils',
                'builtin_interfaces', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs',
                'trajectory_msgs', 'std_srvs')

PROBE = textwrap.dedent("""
    import importlib
    import json
    import sys

    ROS = set(sys.argv[2].split(','))
    attempts = []

    class Spy:
        # Records every attempt to import a ROS package, even one caught by try/except.
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in ROS:
                attempts.append(name)
            return None

    sys.meta_path.insert(0, Spy())
    for module in sys.argv[1].split(','):
        importlib.import_module(module)
    loaded = sorted(m for m in sys.modules if m.split('.')[0] in ROS)
    print(json.dumps({'attempts': attempts, 'loaded': loaded,
                      'rclpy': 'rclpy' in sys.modules}))
""")


def _probe(modules):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    out = subprocess.run([sys.executable, '-c', PROBE, ','.join(modules), ','.join(ROS_PACKAGES)],
                         env=env, cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_walk_finds_every_system_core():
    """The walk sees each registered system's core, params and analysis as ROS-free."""
    from ilc_ros.systems import names
    for name in names():
        assert f'ilc_ros.systems.{name}.params' in MODULES
        assert f'ilc_ros.systems.{name}.analysis' in MODULES
        assert any(m.startswith(f'ilc_ros.systems.{name}.core') for m in MODULES), name
        assert f'ilc_ros.systems.{name}.nodes.plant' not in MODULES
    assert 'ilc_ros.core.models.puma560' in MODULES and 'ilc_ros.bag.writer' in MODULES


def test_ros_free_modules_import_without_rclpy():
    """Every module outside ros/, cli/ and the systems' nodes/ imports no ROS package at all."""
    result = _probe(MODULES)
    assert result['rclpy'] is False
    assert result['loaded'] == [], result
    assert result['attempts'] == [], result


def test_probe_detects_rclpy():
    """Self-check: the probe does see a module that imports rclpy (skipped without ROS)."""
    try:
        import rclpy  # noqa: F401
    except ImportError:
        pytest.skip('rclpy is not installed')
    result = _probe(['ilc_ros.ros.node'])
    assert result['rclpy'] is True and 'rclpy' in result['attempts']


# ---------------------------------------------------------- systems never reach into each other

SYSTEMS_DIR = ROOT / 'ilc_ros' / 'systems'
# (file under ilc_ros/systems, module it imports from another system's folder) still allowed.
#: Imports between system folders that are allowed anyway (none: every system uses another
#: only through its package face).
CROSS_SYSTEM_ALLOWED = set()


def face_names(init_path):
    """Return the public names of a system's package face: its ``__all__`` (read by ast).

    Without ``__all__``, the public names its ``__init__`` binds at the top level.
    """
    tree = ast.parse(init_path.read_text(), str(init_path))
    names = set()
    for node in tree.body:
        targets = []
        if isinstance(node, ast.Assign):
            targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
            if '__all__' in targets:
                return set(ast.literal_eval(node.value))
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            targets = [node.name]
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            targets = [(a.asname or a.name).split('.')[0] for a in node.names]
        names.update(t for t in targets if not t.startswith('_'))
    return names


def cross_system_imports(systems_dir):
    """Every import in ``systems_dir/<name>/**.py`` of another system other than its face.

    Returns ``(file relative to systems_dir, line, module, reason)`` tuples. Allowed: ``import
    ilc_ros.systems.<other>``, ``from ilc_ros.systems import <other>`` and ``from
    ilc_ros.systems.<other> import NAME`` with NAME in that package's ``__all__``; refused:
    anything from its ``core/``, ``nodes/`` or other modules, relative imports included.
    """
    systems = sorted(p.parent.name for p in systems_dir.glob('*/__init__.py'))
    faces = {name: face_names(systems_dir / name / '__init__.py') for name in systems}
    prefix = 'ilc_ros.systems'
    out = []
    for path in sorted(systems_dir.glob('*/**/*.py')):
        rel = path.relative_to(systems_dir)
        me = rel.parts[0]
        package = [*prefix.split('.'), *rel.parts[:-1]]      # the file's package
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                imports = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = package[:len(package) - node.level + 1] if node.level else []
                module = '.'.join(base + (node.module.split('.') if node.module else []))
                imports = [(module, [a.name for a in node.names])]
            else:
                continue
            for module, names in imports:
                parts = module.split('.')
                if parts[:2] != prefix.split('.') or len(parts) < 3:
                    continue
                other = parts[2]
                if other == me or other not in systems:
                    continue
                if len(parts) > 3:
                    out.append((rel.as_posix(), node.lineno, module,
                                f'reaches into {other}: use its package face'))
                elif names is not None:
                    hidden = sorted(set(names) - faces[other])
                    if hidden:
                        out.append((rel.as_posix(), node.lineno, module,
                                    f'{", ".join(hidden)} not in {other}.__all__'))
    return out


def test_systems_use_each_other_only_through_their_package_face():
    """No system imports another's core/, nodes/ or any module but its package __init__."""
    found = cross_system_imports(SYSTEMS_DIR)
    bad = [f for f in found if f[:3:2] not in CROSS_SYSTEM_ALLOWED]
    assert not bad, 'imports between system folders (ilc_ros/systems/...):\n' + '\n'.join(
        f'  {path}:{line}: {module} ({reason})' for path, line, module, reason in bad)


def test_the_cross_system_allowlist_holds_only_imports_that_exist():
    """An allowlist entry whose import is gone is deleted with it, not left to re-admit one."""
    found = {f[:3:2] for f in cross_system_imports(SYSTEMS_DIR)}
    stale = sorted(CROSS_SYSTEM_ALLOWED - found)
    assert not stale, f'remove these from CROSS_SYSTEM_ALLOWED: {stale}'


def test_the_cross_system_check_sees_every_way_in(tmp_path):
    """Self-check on a made-up tree: each way into another system is named, the face is not."""
    for name, init in (('alpha', "__all__ = ['SYSTEM', 'Law']\n"), ('beta', 'SYSTEM = 1\n')):
        (tmp_path / name / 'core').mkdir(parents=True)
        (tmp_path / name / '__init__.py').write_text(init)
        (tmp_path / name / 'core' / '__init__.py').write_text('')
    (tmp_path / 'beta' / 'core' / 'use.py').write_text(textwrap.dedent("""\
        import ilc_ros.systems.alpha
        from ilc_ros.systems import alpha
        from ilc_ros.systems.alpha import Law, SYSTEM
        from ilc_ros.systems.beta.core import use
        from ilc_ros.systems.alpha.core import law
        import ilc_ros.systems.alpha.core.law
        from ilc_ros.systems.alpha import core, Law
        from ...alpha.core.law import Law


        def later():
            from ilc_ros.systems.alpha.nodes import plant
        """))
    found = [(path, line, module) for path, line, module, _ in cross_system_imports(tmp_path)]
    assert found == [
        ('beta/core/use.py', 5, 'ilc_ros.systems.alpha.core'),
        ('beta/core/use.py', 6, 'ilc_ros.systems.alpha.core.law'),
        ('beta/core/use.py', 7, 'ilc_ros.systems.alpha'),
        ('beta/core/use.py', 8, 'ilc_ros.systems.alpha.core.law'),
        ('beta/core/use.py', 12, 'ilc_ros.systems.alpha.nodes'),
    ]


def test_every_face_name_resolves_and_importing_a_face_stays_cheap():
    """Each name of a system's ``__all__`` imports; importing its package loads no module of it.

    The face's heavy names load on first use (PEP 562), so ``import ilc_ros.systems.<name>``
    (what reading a spec starts with) imports no ``core``, ``nodes`` or other module of a system.
    """
    from ilc_ros.systems import names
    code = textwrap.dedent("""
        import importlib
        import json
        import sys
        for name in sys.argv[1].split(','):
            importlib.import_module('ilc_ros.systems.' + name)
        print(json.dumps(sorted(m for m in sys.modules if m.startswith('ilc_ros.systems.')
                                and m.count('.') > 2)))
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    out = subprocess.run([sys.executable, '-c', code, ','.join(names())], env=env,
                         cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
    for name in names():
        package = importlib.import_module(f'ilc_ros.systems.{name}')
        for attr in face_names(SYSTEMS_DIR / name / '__init__.py'):
            assert getattr(package, attr) is not None, f'{name}.{attr}'


BASES = ('ros/trial_plant.py', 'ros/trial_controller.py', 'ros/joint_controller.py')


def _private_names(tree):
    """Names ``_x`` a module defines: methods and ``self._x = ...`` attributes."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) \
                and node.name.startswith('_') and not node.name.startswith('__'):
            out.add(node.name)
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) \
                and isinstance(node.value, ast.Name) and node.value.id == 'self' \
                and node.attr.startswith('_') and not node.attr.startswith('__'):
            out.add(node.attr)
    return out


def test_no_node_reaches_into_a_base_s_private_state():
    """A system's node uses only the node bases' public members (its own _names are its own)."""
    base = set()
    for rel in BASES:
        base |= _private_names(ast.parse((ROOT / 'ilc_ros' / rel).read_text()))
    bad = []
    for path in sorted((ROOT / 'ilc_ros' / 'systems').glob('*/nodes/*.py')):
        tree = ast.parse(path.read_text())
        own = _private_names(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id == 'self' and node.attr in base - own:
                bad.append(f'{path.relative_to(ROOT)}:{node.lineno}: self.{node.attr}')
    assert not bad, "nodes using a base's private members:\n" + '\n'.join(bad)
