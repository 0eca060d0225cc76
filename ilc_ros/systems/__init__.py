"""The system registry: one entry per system folder.

Adding a system is one folder (``ilc_ros/systems/<name>/``, exporting ``SYSTEM``) plus one line
here. Everything shared (the experiment, analysis, replay and sweep commands, the recorder,
``setup.py``, the tests) reads this registry and names no system.
"""

from ilc_ros.systems.base import load

#: name -> where its SystemSpec lives (imported on first use; importing the registry is cheap).
REGISTRY = {
    'kuc1991': 'ilc_ros.systems.kuc1991:SYSTEM',
    'jiang2002': 'ilc_ros.systems.jiang2002:SYSTEM',
    'spacearm': 'ilc_ros.systems.spacearm:SYSTEM',
    'tseng1991': 'ilc_ros.systems.tseng1991:SYSTEM',
}

#: The system ``ilc_experiment`` runs when none is named (the README's quickstart).
DEFAULT = 'kuc1991'


def names():
    """Return the registered system names, in registry order."""
    return tuple(REGISTRY)


def get(name):
    """Return the :class:`~ilc_ros.systems.base.SystemSpec` of ``name`` (KeyError if unknown)."""
    if name not in REGISTRY:
        raise KeyError(f'unknown system {name!r}; known: {", ".join(REGISTRY)}')
    return load(REGISTRY[name])


def all_systems():
    """Return every registered SystemSpec."""
    return tuple(get(name) for name in REGISTRY)
