"""Parameter files: ROS 2 ``ros__parameters`` YAML, read and written, and the error for
a parameter that cannot be used.

A parameter file holds the section of the node ``disparity_node`` (or the wildcard
``/**``); nested keys are the dotted ROS parameter names (``rig.orientation``,
``cam0.model``, ``erp.width`` ...). :func:`load_params_file` reads one into flat names;
what each name means, its default and what is allowed is in :mod:`sphstereo_ros.schema`,
and :mod:`sphstereo_ros.config` turns the flat names into typed configuration. This
module is the bottom layer of the package: it imports nothing else of it.
"""
from __future__ import annotations

import errno
import os
import stat
import uuid
from pathlib import Path
from typing import Mapping

import yaml

NODE_NAME = 'disparity_node'


class ConfigError(ValueError):
    """A rig or parameter value that cannot be used; the message names the key."""


def flatten(nested: Mapping, prefix: str = '') -> dict:
    """Nested dicts -> ``{'a.b.c': value}`` (the ROS parameter names)."""
    flat = {}
    for key, value in nested.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def nest(flat: Mapping) -> dict:
    """``{'a.b': v}`` -> ``{'a': {'b': v}}``; the inverse of :func:`flatten`."""
    nested: dict = {}
    for name, value in flat.items():
        node = nested
        *parents, leaf = name.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested


def load_params_file(path, node_name: str = NODE_NAME) -> dict:
    """Read a ``ros__parameters`` YAML file into flat ROS parameter names.

    Accepts the section of ``node_name`` (also with a leading ``/`` or a
    namespace) or the wildcard ``/**``, merged in that order.

    Raises:
        ConfigError: missing or unreadable file, invalid YAML, no such section.
    """
    path = Path(path)
    document = read_params_document(path)
    if not isinstance(document, Mapping):
        raise ConfigError(f'params file {path}: expected a mapping of node names, got '
                          f'{type(document).__name__}')
    merged: dict = {}
    found = False
    # '/**' applies to every node; a node's own section ('name', '/name' or
    # '/namespace/name') overrides it.
    names = sorted(document, key=lambda k: k != '/**')
    for key in names:
        section = document[key]
        bare = str(key).lstrip('/')
        if key == '/**' or bare == node_name or bare.endswith('/' + node_name):
            if isinstance(section, Mapping) and 'ros__parameters' in section:
                found = True  # an empty one included: no settings, not a missing section
            if isinstance(section, Mapping):
                parameters = section.get('ros__parameters') or {}
                if not isinstance(parameters, Mapping):
                    raise ConfigError(f'params file {path}: {key}: ros__parameters must be a '
                                      f'mapping of parameter names, got '
                                      f'{type(parameters).__name__}')
                merged.update(flatten(parameters))
    if not merged and not found:
        raise ConfigError(f"params file {path}: no '{node_name}: ros__parameters:' section "
                          f'(found top-level keys {sorted(map(str, document))})')
    return merged


def read_params_document(path):
    """The YAML document of the params file ``path``, whatever its sections.

    Raises:
        ConfigError: one line naming the file: not a regular file (a FIFO would block),
            missing or unreadable, not UTF-8, or not valid YAML.
    """
    path = Path(path)
    check_regular_file(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f'params file {path}: cannot read it ({exc.strerror})') from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f'params file {path}: not UTF-8 text ({exc.reason} at byte '
                          f'{exc.start})') from None
    except yaml.YAMLError as exc:
        raise ConfigError(f'params file {path}: {yaml_error(exc)}') from None


def partial_name(path) -> Path:
    """A hidden file beside ``path`` that no other writer uses (the process and a random
    part in its name), for writing ``path`` completely before renaming it into place."""
    path = Path(path)
    return path.with_name(f'.{path.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.partial'
                          f'{path.suffix}')


def check_regular_file(path) -> None:
    """``ConfigError`` for a params file that exists but is not a regular file (a FIFO,
    a device, a folder): reading one would block or fail. A missing file is left to the
    reader, whose error names it."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except OSError:
        return
    if not stat.S_ISREG(mode):
        kind = 'a folder' if stat.S_ISDIR(mode) else 'a FIFO' if stat.S_ISFIFO(mode) else \
            'not a regular file'
        raise ConfigError(f'params file {path}: {kind}; expected a regular YAML file')


def output_target(path) -> Path:
    """The file a writer of ``path`` replaces: ``path`` itself when it is missing or a
    regular file; for a symbolic link, the file it points to (written through: the link
    stays, as in a ``colcon build --symlink-install`` tree).

    Raises:
        OSError: naming what is there instead (its ``strerror`` says it): a device, FIFO,
            socket or folder, or a link to a missing file or to one of those. Nothing is
            written over them.
    """
    path = Path(path)
    target = path
    if path.is_symlink():
        target = Path(os.path.realpath(path))
        if not target.exists():
            raise OSError(errno.ENOENT, f'a symbolic link to the missing {target}; not '
                          'written through', str(path))
    try:
        mode = target.stat().st_mode
    except FileNotFoundError:
        return target
    if not stat.S_ISREG(mode):
        kind = _KINDS.get(stat.S_IFMT(mode), 'not a regular file')
        via = f' (the target of the link {path})' if target != path else ''
        raise OSError(errno.EINVAL, f'{kind}{via}, not a regular file; nothing written',
                      str(path))
    return target


_KINDS = {stat.S_IFCHR: 'a character device', stat.S_IFBLK: 'a block device',
          stat.S_IFIFO: 'a FIFO', stat.S_IFSOCK: 'a socket', stat.S_IFDIR: 'a folder'}


def replace_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a hidden partial file beside it and a rename, so
    that an earlier file is only ever replaced by a complete one, also with several
    writers at once (each has a partial file of its own: :func:`partial_name`). A
    symbolic link is written through, anything but a regular file refused
    (:func:`output_target`). On an ``OSError`` the partial file is removed (where the file
    system lets it) and the error raised."""
    path = output_target(path)
    partial = partial_name(path)
    try:
        partial.write_text(text)
        partial.replace(path)
    except OSError:
        try:
            partial.unlink(missing_ok=True)
        except OSError:  # a read-only file system: nothing was written either
            pass
        raise


def yaml_error(exc) -> str:
    """One line for a YAML parse error: where and what."""
    mark = getattr(exc, 'problem_mark', None)
    where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
    what = ' '.join(str(getattr(exc, 'problem', None) or exc).split())  # one line
    return f'not valid YAML{where}: {what}'
