"""disparity_node's parameters, declared from the package's one schema.

Every parameter, with its type, default, allowed values, unit and change class, is in
:mod:`sphstereo_ros.schema` (the table :data:`~sphstereo_ros.schema.SPECS`).
:func:`declare` declares them on a node (read-only: the node builds its maps and flow
model at start-up), checks every value and returns them as a flat dict; the node then
parses them once into configuration (:func:`sphstereo_ros.config.pipeline_config` and
:func:`sphstereo_ros.config.node_config`).

Numbers are declared with dynamic typing, so that ``195`` and ``195.0`` are both
accepted where a float is expected, and an empty YAML list (``intrinsics: []``,
which the ROS YAML parser turns into "not set") reads as an empty list.
"""
from __future__ import annotations

import contextlib
import difflib
from typing import Mapping

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from ..config import check_setting_keys
from ..params import ConfigError
from ..schema import (PIPELINE_SECTIONS, SPECS, VIEW_NAME, VIEW_SPECS, Spec, spec as spec_of,
                      view_specs)

#: Prefixes of the keys that the pipelines read (sphstereo_ros.config.pipeline_config).
PIPELINE_PREFIXES = tuple(f'{section}.' for section in PIPELINE_SECTIONS)


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The dynamically typed descriptor of ``spec`` (checked by :meth:`Spec.check`); the
    description ends with the unit and the change class. Read-only for change class
    ``fixed`` (the node's interface: set at start-up), settable otherwise (docs/node.md,
    "Live tuning"). A number bounded on both sides carries its range (``IntegerRange`` /
    ``FloatingPointRange``: rqt shows a slider)."""
    unit = f'; {spec.unit}' if spec.unit else ''
    if spec.change == 'fixed':
        unit += '; read-only: part of the node\'s interface, set at start-up'
    ranges = {}
    if spec.low is not None and spec.high is not None:
        if spec.kind == 'int':
            ranges['integer_range'] = [IntegerRange(from_value=int(spec.low),
                                                    to_value=int(spec.high), step=1)]
        elif spec.kind == 'float':
            ranges['floating_point_range'] = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    return ParameterDescriptor(name=spec.name,
                               description=f'{spec.description} ({spec.change}{unit})',
                               additional_constraints=spec.allowed,
                               read_only=spec.change == 'fixed',
                               dynamic_typing=True, **ranges)


def declare(node, specs=SPECS) -> dict:
    """Declare ``specs`` on ``node``; return ``{name: checked value}`` (None: not set).

    Raises:
        ConfigError: the first value that is not allowed (one line naming it, also where
            rclpy refuses a value outside the descriptor's range first).
    """
    from rclpy.exceptions import InvalidParameterValueException
    values = {}
    given = getattr(node, '_parameter_overrides', {})
    for spec in specs:
        if spec.default is None and spec.name in given and \
                given[spec.name].value == UNSET_TEXT:
            # `ros2 param dump` writes an unset parameter as YAML null, which rcl reads
            # back as the string 'null': it means "not set", so the dump loads back
            del given[spec.name]
        try:
            parameter = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except InvalidParameterValueException as exc:
            given = overrides(node).get(spec.name)
            spec.check(given)  # raises with the key, the value and what is allowed
            raise ConfigError(f'parameter {spec.name}: got {given!r}, refused: '
                              f'{" ".join(str(exc).split())}') from None
        values[spec.name] = spec.check(parameter.value)
        if spec.name.startswith('topics.') and values[spec.name] is not None:
            check_topic_name(node, spec.name, values[spec.name])
    return values


#: What rcl's YAML parser makes of ``null`` (a string): "not set" for a parameter whose
#: default is unset.
UNSET_TEXT = 'null'

#: Parameters of ROS itself that a node accepts besides its own (REP-2003 QoS overrides,
#: simulated time, the type description service of Jazzy).
ROS_OWN = ('use_sim_time', 'start_type_description_service')
ROS_OWN_PREFIXES = ('qos_overrides.',)


def overrides(node) -> dict:
    """``{name: value}`` of every parameter given to ``node`` (params files, ``-p``,
    ``parameter_overrides``), declared or not. rclpy keeps them on the node as
    ``_parameter_overrides``, which has no public accessor."""
    return {name: parameter.value
            for name, parameter in getattr(node, '_parameter_overrides', {}).items()}


def specs_for(given: Mapping) -> tuple:
    """Every spec of the node given the flat parameters ``given``: :data:`SPECS`, and
    ``views.<name>.*`` for each name of ``views.names`` (none while that value is not a
    list of names: its declaration then says why)."""
    try:
        names = spec_of('views.names').check(given.get('views.names')) or []
    except ConfigError:
        names = []
    return SPECS + tuple(s for name in names for s in view_specs(name))


def check_given(node, specs=None) -> None:
    """``ConfigError`` for a parameter given to ``node`` that it does not have: under the
    pipeline's sections with the command line's own text (``flow.backnd: unknown
    parameter; ...``, a mapping where a list belongs), elsewhere naming the closest
    parameter. ROS's own parameters (``use_sim_time``, ``qos_overrides.*``) pass."""
    check_known(overrides(node), node.get_name(), specs)


def check_known(given: dict, node_name: str, specs=None) -> None:
    """:func:`check_given` for flat parameters ``given`` (a params file's, as
    ``sphstereo bag`` reads it) of the node ``node_name``; ``specs``: by default
    :func:`specs_for` ``given``."""
    known = {spec.name for spec in (specs_for(given) if specs is None else specs)}
    unknown = {name: value for name, value in given.items() if name not in known
               and name not in ROS_OWN and not name.startswith(ROS_OWN_PREFIXES)}
    if not unknown:
        return
    if any(k.split('.')[0] in PIPELINE_SECTIONS for k in unknown):
        check_setting_keys({k: v for k, v in given.items()
                            if k.split('.')[0] in PIPELINE_SECTIONS})
    name = sorted(unknown)[0]
    parts = name.split('.')
    if len(parts) == 3 and parts[0] == 'views' and \
            f'views.{VIEW_NAME}.{parts[2]}' in {s.name for s in VIEW_SPECS}:
        raise ConfigError(f'{name}: the view {parts[1]!r} is not one of views.names '
                          f'{given.get("views.names") or []} (docs/node.md, "Depth views")')
    close = difflib.get_close_matches(name, sorted(known), n=1)
    hint = f'; did you mean {close[0]}?' if close else ''
    raise ConfigError(f'{name}: unknown parameter of {node_name}{hint} (docs/node.md '
                      'lists them all)')


def check_topic_name(node, name: str, topic: str) -> str:
    """The fully qualified name of ``topic`` for ``node`` (its namespace, ``~`` and
    substitutions expanded).

    Raises:
        ConfigError: naming the parameter ``name`` when rclpy would refuse the topic.
    """
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        full = expand_topic_name(topic, node.get_name(), node.get_namespace())
        validate_full_topic_name(full)
    except (InvalidTopicNameException, ValueError) as exc:
        reason = str(exc).splitlines()[0].split(', at /')[0]  # no C source location
        reason = reason.removeprefix('Invalid topic name: ').rstrip(':')
        raise ConfigError(f'parameter {name}: got {topic!r}, expected a valid ROS topic '
                          f'name ({reason})') from None
    return full


class StartupQosErrors:
    """Node mixin: a publisher or subscription that rclpy cannot create with the QoS
    overrides given (``qos_overrides.<topic>.*`` parameters, REP-2003) is a
    ``ConfigError`` naming the topic's overrides, so that start-up ends with one line
    instead of rclpy's traceback."""

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        with self._qos_overrides_of(topic, 'publisher', kwargs):
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        with self._qos_overrides_of(topic, 'subscription', kwargs):
            return super().create_subscription(msg_type, topic, callback, qos_profile,
                                               **kwargs)

    @contextlib.contextmanager
    def _qos_overrides_of(self, topic: str, entity: str, kwargs: dict):
        if kwargs.get('qos_overriding_options') is None:
            yield
            return
        from rclpy.exceptions import ParameterException
        try:
            yield
        except (RuntimeError, ParameterException) as exc:  # RCLError is a RuntimeError
            full = self.resolve_topic_name(topic)
            text = ' '.join(str(exc).split(', at /')[0].split())
            raise ConfigError(f'parameter qos_overrides.{full}.{entity}.*: cannot create the '
                              f'{entity} of {full} with these QoS overrides: {text}') from None


def pipeline_params(values: Mapping) -> dict:
    """The flat parameters of :func:`sphstereo_ros.config.pipeline_config`: set values
    only."""
    return {name: value for name, value in values.items()
            if value is not None and name.startswith(PIPELINE_PREFIXES)}
