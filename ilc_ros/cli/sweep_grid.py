"""ilc_sweep, stage 1: the grid: ``--grid`` items to checked values, and the configurations.

Grid names are parameter names of the system's nodes, ``NODE.PARAM`` (``controller.beta``) or
just ``PARAM`` where one node has it; each value is YAML (``0.5``, ``[0.5,0.5,0.5]``, ``pd_q``),
and a number given for a per-joint list parameter is used for every joint. Every value is
checked against the parameter tables before anything runs. Each configuration (one value per
grid parameter, and a seed) has a key: a hash of its settings and iteration count.
"""

import hashlib
import itertools
import json

from ilc_ros.cli.common import UsageError
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value


def split_values(text):
    """Split ``v1,v2,...`` at the commas outside brackets (``[1,2],[3,4]`` is two values)."""
    out, depth, cur = [], 0, ''
    for ch in text:
        if ch in '[{':
            depth += 1
        elif ch in ']}':
            depth -= 1
        if ch == ',' and depth == 0:
            out.append(cur)
            cur = ''
        else:
            cur += ch
    out.append(cur)
    return [v.strip() for v in out]


def resolve_name(system, name):
    """Return ``(executable, param)`` of a grid name (``NODE.PARAM`` or a unique ``PARAM``)."""
    node, dot, param = name.rpartition('.')
    if dot:
        spec = next((n for n in system.nodes if node in (n.role, n.executable)), None)
        if spec is None:
            raise UsageError(f'--grid {name}: system {system.name} has no node {node!r}; its '
                             f'nodes: {", ".join(n.role for n in system.nodes)}')
        if param not in {s.name for s in spec.table}:
            raise UsageError(f'--grid {name}: {spec.executable} has no parameter {param!r}')
        return spec.executable, param
    owners = [n for n in system.nodes if name in {s.name for s in n.table}]
    if not owners:
        raise UsageError(f'--grid {name}: no node of {system.name} has a parameter {name!r}')
    if len(owners) > 1:
        raise UsageError(f'--grid {name}: several nodes have it '
                         f'({", ".join(n.role for n in owners)}); name one, e.g. '
                         f'{owners[0].role}.{name}')
    return owners[0].executable, name


def parse_grid(system, items):
    """``--grid`` items -> list of ``(label, executable, param, [values])`` (values checked)."""
    import yaml
    out = []
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name or not text:
            raise UsageError(f'--grid {item!r}: expected NAME=V1,V2,..., e.g. beta=0.3,0.6')
        exe, param = resolve_name(system, name.strip())
        spec = next(s for n in system.nodes if n.executable == exe for s in n.table
                    if s.name == param)
        values = []
        for raw in split_values(text):
            try:
                value = yaml.safe_load(raw)
            except yaml.YAMLError as exc:
                raise UsageError(f'--grid {name}: {raw!r} is not YAML: {exc}') from None
            if isinstance(spec.default, list) and isinstance(value, (int, float)) \
                    and not isinstance(value, bool):
                value = [float(value) if spec.kind is float else value] \
                    * (len(spec.default) or 1)
            if isinstance(spec.default, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            reason = check_value(spec, value)     # its row; combinations: configurations()
            if reason:
                raise UsageError(f'--grid {name}: {exe}: {reason}')
            values.append(value)
        if len(values) != len({json.dumps(v) for v in values}):
            raise UsageError(f'--grid {name}: a value is repeated')
        out.append((name.strip(), exe, param, values))
    if len({(exe, param) for _, exe, param, _ in out}) != len(out):
        raise UsageError('--grid: a parameter is given twice')
    return out


def seed_params(system):
    """Return ``[(executable, 'seed')]`` of the nodes that have a ``seed`` parameter."""
    return [(n.executable, 'seed') for n in system.nodes if 'seed' in {s.name for s in n.table}]


def configurations(system, base, grid, seeds, iterations):
    """Return every configuration: dicts with key, index, grid values, seed, settings."""
    seeded = seed_params(system)
    if seeds > 1 and not seeded:
        raise UsageError(f'--seeds {seeds}: system {system.name} has no seed parameter (its '
                         'batch run is deterministic); use --seeds 1')
    out = []
    combos = itertools.product(*[values for *_, values in grid]) if grid else [()]
    for combo in combos:
        for seed in range(seeds):
            over = {exe: dict(values) for exe, values in base.items()}
            for (_, exe, param, _), value in zip(grid, combo):
                over.setdefault(exe, {})[param] = value
            if seeds > 1:
                defaults = system.defaults()
                for exe, param in seeded:
                    first = over.get(exe, {}).get(param, defaults[exe][param])
                    over.setdefault(exe, {})[param] = first + seed
            try:
                settings = system.settings(over)
            except IlcConfigError as exc:
                raise UsageError(str(exc)) from None
            ident = json.dumps({'system': system.name, 'settings': settings,
                                'iterations': iterations}, sort_keys=True)
            out.append({'key': hashlib.sha256(ident.encode()).hexdigest()[:16],
                        'index': len(out),
                        'grid': {label: value for (label, *_), value in zip(grid, combo)},
                        'seed': seed, 'settings': settings, 'iterations': iterations})
    return out
