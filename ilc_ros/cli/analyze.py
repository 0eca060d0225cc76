"""ilc_analyze: analyse a recorded run: table, the paper's claims as measured, CSV, figure.

    ilc_analyze BAG [--figure out.png] [--csv out.csv] [--no-figure] [--allow-truncated]

The system is read from the bag's metadata (``ilc_ros.system`` in custom_data), so one command
serves every system; ``--system`` names it for a bag that lacks it.
"""

import argparse
import os

from ilc_ros import systems
from ilc_ros.cli.common import bag_options, main_wrapper, UsageError
from ilc_ros.core.errors import BagError
from ilc_ros.systems.base import load


def system_of_bag(path, allow_truncated=False):
    """Return the registry name recorded in a bag (UsageError/BagError if there is none)."""
    from ilc_ros.bag import open_bag
    reader = open_bag(path, allow_truncated=allow_truncated)
    name = reader.custom_data.get('ilc_ros.system')
    if not name:
        raise UsageError(f'{path} does not say which system it records (no ilc_ros.system in '
                         f'its metadata); name it with --system ({", ".join(systems.names())})')
    if name not in systems.names():
        raise UsageError(f'{path} records system {name!r}, which this version does not know '
                         f'(known: {", ".join(systems.names())})')
    return name


def analyse(system, bag, figure=True, figure_path=None, csv_path=None, allow_truncated=False,
            out=print):
    """Load, tabulate, check the claims, write the CSV and the figure; return the data."""
    analysis = load(system.analysis)
    data = analysis.load(bag, allow_truncated=allow_truncated)
    base = bag if os.path.isdir(bag) else os.path.dirname(bag) or '.'
    table = analysis.table(data)
    out(table)
    try:
        with open(os.path.join(base, 'table.txt'), 'w', encoding='utf-8') as f:
            f.write(table + '\n')
    except OSError:
        pass
    claims = analysis.claims(data)
    if not claims:
        raise BagError(f'{bag}: no trial was completed and learned from, nothing to analyse '
                       '(see the status column above)')
    text = analysis.format_claims(claims)
    if text:
        out(text)
    analysis.write_csv(data, csv_path or os.path.join(base, 'table.csv'))
    if figure:
        out(f'figure: {analysis.figure(data, figure_path or os.path.join(base, "figure.png"))}')
    return data


def _main(argv):
    parser = argparse.ArgumentParser(prog='ilc_analyze', description=__doc__.splitlines()[0],
                                     parents=[bag_options()])
    parser.add_argument('bag', help='bag folder (with metadata.yaml) or .mcap file')
    parser.add_argument('--system', choices=systems.names(),
                        help='the system, for a bag whose metadata does not name it')
    parser.add_argument('--figure', metavar='PNG', help='figure to write (default: '
                        '<bag>/figure.png)')
    parser.add_argument('--csv', metavar='CSV', help='table to write (default: <bag>/table.csv)')
    parser.add_argument('--no-figure', action='store_true')
    args = parser.parse_args(argv)
    name = args.system or system_of_bag(args.bag, args.allow_truncated)
    analyse(systems.get(name), args.bag, figure=not args.no_figure, figure_path=args.figure,
            csv_path=args.csv, allow_truncated=args.allow_truncated)
    return 0


def main(argv=None):
    """Console script ``ilc_analyze``."""
    return main_wrapper('ilc_analyze', _main, argv)


if __name__ == '__main__':
    raise SystemExit(main())
