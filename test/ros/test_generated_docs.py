"""The generated tables of the docs (parameters, topics, camera models, where things are)
are those the code makes (no drift)."""
import dataclasses

import pytest

from sphstereo_ros import schema
from sphstereo_ros.geometry import camera_models
from sphstereo_ros.ros import generated_docs, outputs, sim_node


@pytest.fixture(scope='module')
def node_md(repo_root):
    return (repo_root / 'docs' / 'node.md').read_text()


def test_every_generated_block_is_up_to_date(repo_root):
    assert generated_docs.stale(repo_root) == [], (
        'run python -m sphstereo_ros.ros.generated_docs in the checkout')


def test_the_blocks_hold_every_record(repo_root, node_md):
    for specs in (schema.SPECS, sim_node.SPECS):
        for spec in specs:
            assert f'| `{spec.name}` |' in node_md, spec.name
    topics = generated_docs.block(node_md, 'topics: disparity_node')
    for o in outputs.OUTPUTS.values():
        assert f'| `{outputs.default_topic(o)}` |' in topics, o.key
    models = generated_docs.block((repo_root / 'docs' / 'conventions.md').read_text(),
                                  'camera models')
    for name in camera_models.MODELS:
        assert f'| `{name}` |' in models, name


def test_a_changed_record_shows_as_a_stale_block(node_md):
    changed = [dataclasses.replace(s, default=25.0) if s.name == 'rate_hz' else s
               for s in sim_node.SPECS]
    fresh = generated_docs.update(node_md, {'parameters: sim_node':
                                            schema.markdown_table(changed)})
    assert fresh != node_md and '| `rate_hz` | float | `25.0` |' in fresh
    assert generated_docs.update(fresh, {'parameters: sim_node':
                                         schema.markdown_table(sim_node.SPECS)}) == node_md
    with pytest.raises(ValueError, match='parameters: other_node'):
        generated_docs.update(node_md, {'parameters: other_node': 'x'})


def test_readme_copies_the_where_things_are_table_of_code_md(repo_root):
    readme = generated_docs.block((repo_root / 'README.md').read_text(),
                                  generated_docs.WHERE)
    source = generated_docs.block((repo_root / 'docs' / 'code.md').read_text(),
                                  generated_docs.WHERE)
    assert '](calibration.md)' in source and '](docs/calibration.md)' in readme
    assert readme == source.replace('](calibration.md)', '](docs/calibration.md)')
    assert readme.count('\n| `') >= 10  # the table, not an empty block


def test_check_reports_a_stale_file_and_regeneration_mends_it(tmp_path, repo_root, capsys):
    for name in generated_docs.BLOCKS:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text((repo_root / name).read_text())
    (tmp_path / 'docs' / 'code.md').write_text((repo_root / 'docs' / 'code.md').read_text())
    assert generated_docs.main(['--root', str(tmp_path), '--check']) == 0
    node = tmp_path / 'docs' / 'node.md'
    node.write_text(node.read_text().replace('| `queue_size` | int | `5` |',
                                             '| `queue_size` | int | `7` |'))
    assert generated_docs.main(['--root', str(tmp_path), '--check']) == 1
    assert 'docs/node.md' in capsys.readouterr().out
    assert generated_docs.main(['--root', str(tmp_path)]) == 0
    assert node.read_text() == (repo_root / 'docs' / 'node.md').read_text()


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
