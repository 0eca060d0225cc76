"""Public names of a package imported on first use (PEP 562), so importing it stays cheap.

A system's package ``__init__`` is its public face: the names another system may use. The
registry imports every system's package to read its ``SYSTEM``, so a face that exported heavy
names eagerly would make reading the registry import every system's core. Instead::

    __all__ = ['SYSTEM', 'VisualIlcConfig']
    __getattr__, __dir__ = lazy_exports(__name__, {
        'VisualIlcConfig': 'ilc_ros.systems.jiang2002.core.law',
    })

``from ilc_ros.systems.jiang2002 import VisualIlcConfig`` then imports ``core.law`` at that
moment and not before.
"""

import importlib
import sys


def lazy_exports(package, names):
    """Return a module ``__getattr__`` and ``__dir__`` that import ``names`` on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : dict
        Public name -> the module (dotted path) that defines it under that name.

    Returns
    -------
    (callable, callable)
        ``__getattr__(name)`` imports the module of ``name``, caches the value in the package's
        namespace and returns it (AttributeError for a name not in ``names``); ``__dir__()``
        lists the package's namespace with the lazy names.
    """
    names = dict(names)
    namespace = sys.modules[package].__dict__

    def __getattr__(name):   # noqa: N807 -- the module hook's name is fixed by PEP 562
        if name not in names:
            raise AttributeError(f'module {package!r} has no attribute {name!r}')
        value = getattr(importlib.import_module(names[name]), name)
        namespace[name] = value
        return value

    def __dir__():   # noqa: N807
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__
