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
from typing import Mapping

from rcl_interfaces.msg import ParameterDescriptor

from ..params import ConfigError
from ..schema import PIPELINE_SECTIONS, SPECS, Spec

#: Prefixes of the keys that the pipelines read (sphstereo_ros.config.pipeline_config).
PIPELINE_PREFIXES = tuple(f'{section}.' for section in PIPELINE_SECTIONS)


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The read-only, dynamically typed descriptor of ``spec`` (checked by
    :meth:`Spec.check`); the description ends with the unit and the change class."""
    unit = f'; {spec.unit}' if spec.unit else ''
    return ParameterDescriptor(name=spec.name,
                               description=f'{spec.description} ({spec.change}{unit})',
                               additional_constraints=spec.allowed, read_only=True,
                               dynamic_typing=True)


def declare(node, specs=SPECS) -> dict:
    """Declare ``specs`` on ``node``; return ``{name: checked value}`` (None: not set).

    Raises:
        ConfigError: the first value that is not allowed.
    """
    values = {}
    for spec in specs:
        parameter = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        values[spec.name] = spec.check(parameter.value)
        if spec.name.startswith('topics.') and values[spec.name] is not None:
            check_topic_name(node, spec.name, values[spec.name])
    return values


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
