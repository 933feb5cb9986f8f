"""The generated parts of docs/node.md: one parameter table per node, from its specs.

Each table sits between two marker lines::

    <!-- parameters: disparity_node -->
    | parameter | type | ...
    <!-- end parameters: disparity_node -->

:func:`update` rewrites what lies between them from the declarations
(:data:`sphstereo_ros.schema.SPECS`, :data:`sim_node.SPECS`), so the docs follow the code; a
test checks that docs/node.md is up to date. Regenerate with
``python -m sphstereo_ros.ros.node_docs docs/node.md`` (``--check``: only report).
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from .. import schema
from . import sim_node

TABLES = {'disparity_node': schema.SPECS, 'sim_node': sim_node.SPECS}


def _block(name: str) -> re.Pattern:
    begin, end = f'<!-- parameters: {name} -->', f'<!-- end parameters: {name} -->'
    return re.compile(rf'({begin}\n)(?:.*?\n)?({end})', re.DOTALL)


def update(text: str, tables=None) -> str:
    """``text`` with every marked table regenerated from ``tables`` (name -> specs).

    Raises:
        ValueError: a node's markers are missing (or appear more than once).
    """
    for name, specs in (TABLES if tables is None else tables).items():
        pattern = _block(name)
        if len(pattern.findall(text)) != 1:
            raise ValueError(f'expected one "<!-- parameters: {name} -->" ... "<!-- end '
                             f'parameters: {name} -->" block')
        table = schema.markdown_table(specs)
        text = pattern.sub(lambda m: m.group(1) + table + '\n' + m.group(2), text)
    return text


def main(argv=None) -> int:
    """Rewrite the tables of a Markdown file; with --check, exit 1 if they are stale."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('path', type=Path)
    parser.add_argument('--check', action='store_true')
    args = parser.parse_args(argv)
    text = args.path.read_text()
    fresh = update(text)
    if args.check:
        print(f'{args.path}: ' + ('up to date' if fresh == text else 'stale; regenerate'))
        return int(fresh != text)
    args.path.write_text(fresh)
    return 0


if __name__ == '__main__':
    sys.exit(main())
