"""Every command the README shows exists: scripts, console scripts, sphstereo subcommands
and their options; every local link and picture resolves."""
import re
import shlex

import pytest

from sphstereo_ros.cli import build_parser

CONSOLE_SCRIPTS = ('disparity_node', 'sim_node', 'sphstereo')


@pytest.fixture(scope='module')
def readme(repo_root):
    return (repo_root / 'README.md').read_text()


def command_lines(text):
    """Lines of the README's ```bash blocks, comments dropped, continuations joined."""
    lines = []
    for block in re.findall(r'```(?:bash|sh)\n(.*?)```', text, flags=re.S):
        for line in block.replace('\\\n', ' ').splitlines():
            line = line.split(' #', 1)[0].strip()
            if line and not line.startswith('#'):
                lines.append(line)
    return lines


def sphstereo_calls(text):
    """(subcommand, [options]) of every `sphstereo SUB ...` in code blocks and inline code."""
    calls = []
    candidates = command_lines(text) + re.findall(r'`([^`\n]*sphstereo [a-z][^`\n]*)`', text)
    for line in candidates:
        for part in re.split(r'&&|;|\|', line):
            words = shlex.split(part.replace('<', '').replace('>', ''))
            for i, word in enumerate(words):
                if word.endswith('sphstereo') and i + 1 < len(words) and \
                        not words[i + 1].startswith('-'):
                    calls.append((words[i + 1], [w.split('=')[0] for w in words[i + 2:]
                                                 if w.startswith('--')]))
    return calls


def test_readme_names_the_two_commands_first(readme):
    first = command_lines(readme)[:2]
    assert first == ['bash scripts/demo.sh', 'bash scripts/test.sh']


def test_scripts_the_readme_runs_exist(readme, repo_root):
    scripts = set(re.findall(r'scripts/[\w.]+\.(?:sh|py)', readme))
    assert {'scripts/demo.sh', 'scripts/test.sh'} <= scripts
    for script in scripts:
        assert (repo_root / script).is_file(), script


def test_sphstereo_subcommands_and_options_exist(readme):
    calls = sphstereo_calls(readme)
    assert {sub for sub, _ in calls} >= {'rectify'}
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.dest == 'command').choices
    for sub, options in calls:
        assert sub in subparsers, f'sphstereo {sub} (named in the README) does not exist'
        known = {o for action in subparsers[sub]._actions for o in action.option_strings}
        for option in options:
            assert option in known, f'sphstereo {sub} {option}: no such option'


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    subparsers = next(a for a in parser._actions if a.dest == 'command').choices
    assert {'rectify', 'generate', 'disparity', 'eval'} <= set(subparsers)
    for sub in subparsers:
        with pytest.raises(SystemExit) as exit_info:
            parser.parse_args([sub, '--help'])
        assert exit_info.value.code == 0
        assert f'sphstereo {sub}' in capsys.readouterr().out


def test_ros2_run_targets_are_installed_console_scripts(readme, repo_root):
    import sys
    from pathlib import Path
    named = set(re.findall(r'ros2 run sphstereo_ros (\w+)', readme))
    assert 'disparity_node' in named
    setup = (repo_root / 'setup.py').read_text()
    for name in named | set(CONSOLE_SCRIPTS):
        assert re.search(rf"'{name} = sphstereo_ros\.[\w.]+:\w+'", setup), name
        assert (Path(sys.prefix) / 'lib' / 'sphstereo_ros' / name).exists(), name


def test_local_links_and_pictures_resolve(readme, repo_root):
    targets = re.findall(r'\]\(([^)#\s]+)(?:#[^)]*)?\)', readme)
    local = [t for t in targets if not re.match(r'[a-z]+://', t)]
    assert local
    for target in local:
        assert (repo_root / target).exists(), f'README links to {target}, which is missing'
    for option in re.findall(r'--params-file (\S+\.yaml)', readme):
        path = option.replace('src/sphstereo_ros/', '')
        assert (repo_root / path).is_file(), option


def promises(text: str) -> str:
    """The section '## Promises' of a Markdown text, up to the next section."""
    found = re.search(r'^## Promises\n(.*?)(?=^## )', text, re.M | re.S)
    assert found, 'no "## Promises" section'
    return found.group(1)


def test_the_promises_are_stated_once_in_the_same_words_and_name_real_tests(readme,
                                                                            repo_root):
    node_md = (repo_root / 'docs' / 'node.md').read_text()
    assert readme.count('## Promises') == node_md.count('## Promises') == 1
    stated = promises(readme)
    assert stated == promises(node_md)
    names = re.findall(r'\*\*(.+?)\*\*', stated)
    assert names == ['Never dies of a bad message.', 'One line per reason every 5 s.',
                     'All or none.', 'Every parameter bounded, and checked the same way.']
    for item in stated.split('\n- ')[1:]:
        tests = re.findall(r'`(test/[\w/]+\.py)`', item)
        assert tests, item
        for path in tests:
            assert 'def test_' in (repo_root / path).read_text(), path


def test_every_snippet_that_starts_a_node_loads_the_large_images_profile(readme, repo_root):
    """Without the Fast DDS profile large images are lost between processes (README,
    "Large images over DDS"): a snippet that starts a node sets it, under both names."""
    texts = {'README.md': readme, **{f'docs/{p.name}': p.read_text()
                                     for p in (repo_root / 'docs').glob('*.md')}}
    starting = 0
    for name, text in texts.items():
        for block in re.findall(r'```bash\n(.*?)```', text, re.S):
            if re.search(r'ros2 run sphstereo_ros (sim_node|disparity_node)', block):
                starting += 1
                assert 'FASTRTPS_DEFAULT_PROFILES_FILE=' in block, (name, block)
                assert 'FASTDDS_DEFAULT_PROFILES_FILE=' in block, (name, block)
                assert 'fastdds_large_images.xml' in block, (name, block)
    assert starting >= 5
