"""The one parameter schema and the typed configuration parsed from it."""
import dataclasses

import pytest

from sphstereo_ros import config, schema
from sphstereo_ros.config import (DepthConfig, DeviceConfig, DisConfig, EacsConfig,
                                  FlowConfig, NodeConfig, PipelineConfig, SgbmConfig,
                                  node_config, pipeline_config)
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.params import ConfigError

#: Each configuration object and the schema section its fields are.
SECTIONS = {**{cls: f'flow.{family}' for family, cls in config.FAMILY_CONFIGS.items()},
            EacsConfig: 'eacs', DepthConfig: 'depth'}


def test_every_parameter_is_declared_once_with_a_change_class():
    names = [s.name for s in schema.SPECS]
    assert len(names) == len(set(names))
    assert {s.change for s in schema.SPECS} == set(schema.CHANGE_CLASSES)
    for s in schema.SPECS:
        assert s.description and s.kind in schema.KINDS, s.name
        if s.default is not None and not s.required:
            assert s.check(s.default) == s.default, s.name  # a default is allowed
    with pytest.raises(ValueError):
        schema.Spec(name='x', kind='int', default=0, description='x', change='sometimes')


@pytest.mark.parametrize('name, change', [
    ('rig.rotation', 'rebuild'), ('cam1.intrinsics', 'rebuild'), ('erp.width', 'rebuild'),
    ('flow.backend', 'rebuild'), ('flow.raft.checkpoint', 'rebuild'),
    ('device.cuda_graphs', 'rebuild'), ('pipeline.path', 'rebuild'),
    ('eacs.consistency_px', 'frame'), ('depth.min_range_m', 'frame'),
    ('flow.dis.patch_stride', 'frame'), ('publish_points', 'frame'),
    ('topics.disparity', 'fixed'), ('image_reliability', 'fixed'), ('queue_size', 'fixed'),
])
def test_change_classes_say_what_a_change_costs(name, change):
    assert schema.spec(name).change == change


@pytest.mark.parametrize('cls, section', SECTIONS.items())
def test_config_fields_are_the_schema_keys_with_its_defaults(cls, section):
    fields = {f.name: f.default for f in dataclasses.fields(cls)}
    assert fields == schema.defaults(section)


def test_device_and_node_configs_follow_the_schema():
    device = {f.name: f.default for f in dataclasses.fields(DeviceConfig)}
    assert device == {'path': schema.spec('pipeline.path').default,
                      **schema.defaults('device')}
    node = NodeConfig()
    for s in schema.specs_in(''):
        assert getattr(node, s.key) == s.default, s.name
    assert dict(node.topics) == schema.defaults('topics')
    assert node_config({'queue_size': 9, 'topics.disparity': 'd'}).queue_size == 9
    assert node_config({'topics.disparity': 'd'}).topics['disparity'] == 'd'
    with pytest.raises(dataclasses.FrozenInstanceError):
        node.queue_size = 3


def test_backend_options_and_choices_are_the_schemas():
    from sphstereo_ros.disparity.flow import base, dis, sgbm
    assert base.available_backends() == tuple(sorted(schema.BACKENDS))
    assert schema.spec('flow.backend').choices == tuple(sorted(schema.BACKENDS))
    for name, record in schema.BACKENDS.items():
        options = set(base.backend_options(name)) - {'axis'}
        assert options == set(schema.keys(f'flow.{record.family}')), name
    assert tuple(dis.PRESETS) == schema.spec('flow.dis.preset').choices
    assert dis.SEEDS == schema.spec('flow.dis.seed').choices
    assert tuple(sgbm.MODES) == schema.spec('flow.sgbm.mode').choices


def test_each_backend_is_one_record_and_everything_follows_from_it():
    """The classes the records name carry the record's name, the RAFT ones are the RAFT
    machinery's (their architecture is the record's), and the families, family configs
    and FlowConfig attributes are those of the records."""
    from sphstereo_ros.disparity.flow import base
    from sphstereo_ros.disparity.flow.raft import RaftFlow
    for name, record in schema.BACKENDS.items():
        cls = base.backend_class(name)
        assert cls.name == name and record.name == name
        assert issubclass(cls, RaftFlow) == record.is_raft, name
        assert getattr(cls, 'variant', None) == record.raft, name
        assert set(record.devices) <= {'cpu', 'cuda'} and 'cpu' in record.devices, name
        flow = FlowConfig(backend=name)
        assert flow.record is record and flow.family == record.family
        assert flow.is_raft == record.is_raft
        assert flow.options() == getattr(flow, record.family).options()
    families = {b.family for b in schema.BACKENDS.values()}
    assert set(schema.FLOW_FAMILIES) == families == set(config.FAMILY_CONFIGS)
    assert {f.name for f in dataclasses.fields(FlowConfig)} == {'backend', *families}
    assert FlowConfig(backend='no_such_backend').options() == {}
    assert not FlowConfig(backend='no_such_backend').is_raft


def test_an_option_row_of_no_backend_family_is_refused_at_import():
    """Every flow.<family>.* row gets a field of its family's config: a row under a family
    that no backend has cannot exist (the schema refuses itself)."""
    row = schema.Spec(name='flow.no_such_family.size', kind='int', default=3,
                      description='x', change='frame')
    with pytest.raises(ValueError, match='no_such_family'):
        schema._check_families((*schema.FLOW_SPECS, row))
    schema._check_families(schema.FLOW_SPECS)
    for spec in schema.FLOW_SPECS:
        family = spec.name.split('.')[1]
        assert hasattr(config.FAMILY_CONFIGS[family](), spec.key), spec.name


def _params(**extra):
    return {**config.rig_to_params(make_rig(fisheye_size=160, erp_size=(64, 64))), **extra}


def test_parsing_gives_frozen_typed_objects():
    parsed = pipeline_config(_params(flow={'backend': 'sgbm', 'sgbm': {'num_disparities': 32},
                                           'dis': {'patch_stride': 2}},
                                     eacs={'consistency_px': 1.5}, depth={'min_range_m': 2.0},
                                     device={'corr': 'lowmem'}, pipeline={'path': 'host'},
                                     publish_depth=True, topics={'disparity': 'x'}))
    assert isinstance(parsed, PipelineConfig) and parsed.rig.erp.width == 64
    assert parsed.flow == FlowConfig(backend='sgbm', sgbm=SgbmConfig(num_disparities=32),
                                     dis=DisConfig(patch_stride=2))
    assert parsed.flow.options() == SgbmConfig(num_disparities=32).options()
    assert parsed.eacs == EacsConfig(consistency_px=1.5)
    assert parsed.depth.min_range_m == 2.0
    assert parsed.device == DeviceConfig(path='host', corr='lowmem')
    with pytest.raises(dataclasses.FrozenInstanceError):
        parsed.eacs.consistency_px = 2.0


def test_parsing_is_the_same_for_flat_and_nested_parameters():
    from sphstereo_ros.params import flatten
    nested = _params(eacs={'consistency_px': 1.5}, flow={'dis': {'finest_scale': 1}})
    assert _same(pipeline_config(nested), pipeline_config(flatten(nested)))
    assert not _same(pipeline_config(nested), pipeline_config(_params()))


def _same(a: PipelineConfig, b: PipelineConfig) -> bool:
    """Equal but for the rig (a Rig compares by identity)."""
    return (a.flow, a.eacs, a.depth, a.device) == (b.flow, b.eacs, b.depth, b.device) and \
        config.rig_to_params(a.rig) == config.rig_to_params(b.rig)


@pytest.mark.parametrize('extra, message', [
    ({'eacs': {'consistency_px': -1}}, 'parameter eacs.consistency_px: got -1, expected '
                                       'number >= 0 and <= 1000'),
    ({'depth': {'min_range_m': 0.1}}, r'depth.min_range_m: got 0.1, expected 0 \(no limit\) '
                                      'or more than the baseline'),
    ({'device': {'corr': 'no_such_corr'}}, r"device.corr: got 'no_such_corr', expected auto "
                                           r"\| full"),
    ({'pipeline': {'path': 'no_such_path'}}, r'pipeline.path: got .no_such_path., expected '
                                             r'auto \| host'),
    ({'device': {'corrr': 1}}, 'device.corrr: unknown parameter'),
    ({'flow': {'dis': {'finest': 1}}}, r'flow.dis.finest: unknown parameter'),
    ({'erp': {'widht': 3}}, 'erp.widht: unknown parameter'),
])
def test_parsing_names_the_key(extra, message):
    with pytest.raises(ConfigError, match=message):
        pipeline_config(_params(**extra))


def test_a_camera_change_builds_the_rig_anew_and_keeps_the_rest():
    parsed = pipeline_config(_params())
    camera = dataclasses.replace(parsed.rig.cam0, fov_deg=185.0)
    changed = parsed.with_cameras(camera, parsed.rig.cam1)
    assert changed.rig.cam0.fov_deg == 185.0 and parsed.rig.cam0.fov_deg != 185.0
    assert changed.flow is parsed.flow and changed.eacs is parsed.eacs
    assert changed.rig.R_rect0.shape == (3, 3) and changed.rig.erp is parsed.rig.erp
