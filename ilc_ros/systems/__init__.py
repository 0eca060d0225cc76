"""The system registry: one entry per system folder.

Adding a system is one folder (``ilc_ros/systems/<name>/``, exporting ``SYSTEM``) plus one line
here. Everything shared (the experiment, analysis, replay and sweep commands, the recorder,
``setup.py``, the tests) reads this registry and names no system. A system that lives outside
the package (a user's, or the test suite's toy system) joins through the environment:
``ILC_ROS_SYSTEMS="name=package.module:SYSTEM[,...]"`` (its package on ``PYTHONPATH``).

:func:`get` checks a system against the contract (:meth:`SystemSpec.check`) the first time it
is loaded, so a missing member is an error naming it, before anything runs.
"""

import os

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.systems.base import load

#: name -> where its SystemSpec lives (imported on first use; importing the registry is cheap).
REGISTRY = {
    'kuc1991': 'ilc_ros.systems.kuc1991:SYSTEM',
    'jiang2002': 'ilc_ros.systems.jiang2002:SYSTEM',
    'spacearm': 'ilc_ros.systems.spacearm:SYSTEM',
    'tseng1991': 'ilc_ros.systems.tseng1991:SYSTEM',
    'arm': 'ilc_ros.systems.arm:SYSTEM',
}

#: The system ``ilc_experiment`` runs when none is named (the README's quickstart).
DEFAULT = 'kuc1991'
ENV = 'ILC_ROS_SYSTEMS'
_CHECKED = {}


def _registry():
    """Return the registry plus the systems named in ``$ILC_ROS_SYSTEMS``."""
    out = dict(REGISTRY)
    for item in filter(None, (x.strip() for x in os.environ.get(ENV, '').split(','))):
        name, sep, target = item.partition('=')
        if not sep or not name or ':' not in target:
            raise IlcConfigError(f'{ENV} entries are name=package.module:SYSTEM; got {item!r}')
        out[name.strip()] = target.strip()
    return out


def names():
    """Return the registered system names, in registry order."""
    return tuple(_registry())


def get(name, check=True):
    """Return the :class:`~ilc_ros.systems.base.SystemSpec` of ``name`` (KeyError if unknown).

    ``check``: verify it against the contract (once per process; IlcConfigError naming what is
    missing). ``setup.py`` reads the registry unchecked (no numpy needed to build).
    """
    registry = _registry()
    if name not in registry:
        raise KeyError(f'unknown system {name!r}; known: {", ".join(registry)}')
    spec = load(registry[name])
    if spec.name != name:
        raise IlcConfigError(f'{registry[name]} is system {spec.name!r}, registered as {name!r}')
    if check and name not in _CHECKED:
        _CHECKED[name] = spec.check()
    return spec


def all_systems(check=True):
    """Return every registered SystemSpec."""
    return tuple(get(name, check) for name in _registry())
