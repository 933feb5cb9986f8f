"""docs/node.md describes the parameters the nodes really declare (no drift)."""
import dataclasses

import pytest

from sphstereo_ros import schema
from sphstereo_ros.ros import node_docs, sim_node


@pytest.fixture(scope='module')
def node_md(repo_root):
    return (repo_root / 'docs' / 'node.md').read_text()


def test_parameter_tables_are_generated_from_the_declarations(node_md):
    assert node_docs.update(node_md) == node_md, (
        'docs/node.md is stale: run python -m sphstereo_ros.ros.node_docs docs/node.md')
    for specs in (schema.SPECS, sim_node.SPECS):
        for spec in specs:
            assert f'| `{spec.name}` |' in node_md, spec.name


def test_a_changed_declaration_shows_as_a_stale_table(node_md):
    changed = [dataclasses.replace(s, default=25.0) if s.name == 'rate_hz' else s
               for s in sim_node.SPECS]
    fresh = node_docs.update(node_md, {'sim_node': changed})
    assert fresh != node_md and '| `rate_hz` | float | `25.0` |' in fresh
    with pytest.raises(ValueError, match='parameters: other_node'):
        node_docs.update(node_md, {'other_node': sim_node.SPECS})


def test_every_default_topic_is_documented(node_md):
    topics = [s.default for s in schema.SPECS if s.name.startswith('topics.')]
    for topic in [*topics, 'gt/disparity', '/diagnostics']:
        assert f'`{topic}`' in node_md, topic


def test_a_pipe_in_a_value_does_not_split_the_table_row():
    row = schema.markdown_table([schema.Spec(
        name='x', kind='str', default='a', description='one | two', change='frame',
        choices=('a', 'b'))])
    cells = row.splitlines()[-1].replace('\\|', '').split('|')
    assert len(cells) == 9  # seven cells between eight pipes
