"""The generated parts of the docs: tables made from the package's records, so that the
docs follow the code.

Each generated block sits between two marker lines::

    <!-- parameters: disparity_node -->
    | parameter | type | ...
    <!-- end parameters: disparity_node -->

:data:`BLOCKS` says, per file, which blocks it holds and what makes each one: the
parameter tables of docs/node.md (:data:`sphstereo_ros.schema.SPECS`,
:data:`sim_node.SPECS`, :data:`sphstereo_ros.schema.VIEW_SPECS`), its topics table (:data:`sphstereo_ros.ros.outputs.OUTPUTS`), the
camera models table of docs/conventions.md (:data:`sphstereo_ros.geometry.camera_models.
MODELS`) and README's "Where things are" table, a copy of docs/code.md's (the one written
by hand), its links made relative to the top folder. A test checks that every block is up
to date. Regenerate with ``python -m sphstereo_ros.ros.generated_docs`` in the checkout
(``--check``: only report).
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Callable, Mapping

from .. import schema
from ..geometry import camera_models
from . import outputs, sim_node

#: The hand-written table that README copies.
WHERE = 'where things are'


def _where_things_are(root: Path) -> str:
    """docs/code.md's table, its links to docs pages made relative to the top folder."""
    table = block(read(root / 'docs' / 'code.md'), WHERE).rstrip('\n')
    return re.sub(r'\]\((?!https?:|#|/)([^)]+)\)', r'](docs/\1)', table)


#: file (relative to the checkout) -> {block name -> (root) -> its text}
BLOCKS: Mapping[str, Mapping[str, Callable[[Path], str]]] = {
    'docs/node.md': {
        'parameters: disparity_node': lambda root: schema.markdown_table(schema.SPECS),
        'parameters: sim_node': lambda root: schema.markdown_table(sim_node.SPECS),
        'parameters: views': lambda root: schema.markdown_table(schema.VIEW_SPECS),
        'topics: disparity_node': lambda root: outputs.markdown_table(),
    },
    'docs/conventions.md': {'camera models': lambda root: camera_models.markdown_table()},
    'README.md': {WHERE: _where_things_are},
}


def read(path: Path) -> str:
    return path.read_text(encoding='utf-8')


def _pattern(name: str) -> re.Pattern:
    begin, end = re.escape(f'<!-- {name} -->'), re.escape(f'<!-- end {name} -->')
    return re.compile(rf'({begin}\n)(.*?\n)?({end})', re.DOTALL)


def block(text: str, name: str) -> str:
    """What lies between the markers of block ``name`` in ``text``.

    Raises:
        ValueError: the markers are missing, or appear more than once.
    """
    found = _pattern(name).findall(text)
    if len(found) != 1:
        raise ValueError(f'expected one "<!-- {name} -->" ... "<!-- end {name} -->" block, '
                         f'found {len(found)}')
    return found[0][1]


def update(text: str, blocks: Mapping[str, str]) -> str:
    """``text`` with each block named in ``blocks`` replaced by its new content.

    Raises:
        ValueError: a block's markers are missing (or appear more than once).
    """
    for name, content in blocks.items():
        block(text, name)  # exactly one
        text = _pattern(name).sub(lambda m: m.group(1) + content.rstrip('\n') + '\n' +
                                  m.group(3), text)
    return text


def fresh(root: Path) -> dict:
    """``{file: its text with every block regenerated}`` for the files of :data:`BLOCKS`."""
    out = {}
    for name, makers in BLOCKS.items():
        text = read(root / name)
        out[name] = update(text, {block_name: make(root) for block_name, make in makers.items()})
    return out


def stale(root: Path) -> list[str]:
    """The files of :data:`BLOCKS` whose generated blocks are not up to date."""
    return [name for name, text in fresh(root).items() if text != read(root / name)]


def main(argv=None) -> int:
    """Regenerate the blocks of every file; with --check, exit 1 if any is stale."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--root', type=Path, default=Path('.'),
                        help='the checkout (default: the current folder)')
    parser.add_argument('--check', action='store_true', help='only report stale files')
    args = parser.parse_args(argv)
    if args.check:
        names = stale(args.root)
        print('stale, regenerate: ' + ', '.join(names) if names else 'up to date')
        return int(bool(names))
    for name, text in fresh(args.root).items():
        if text != read(args.root / name):
            (args.root / name).write_text(text, encoding='utf-8')
            print(f'{name}: regenerated')
    return 0


if __name__ == '__main__':
    sys.exit(main())
