"""disparity_node's output records (sphstereo_ros/ros/outputs.py): each is one record, and
the schema's switches and topics, the pipeline's needs and the prepared constants follow
from them."""
import math

import numpy as np
import pytest

from sphstereo_ros import schema
from sphstereo_ros.config import node_config, pipeline_config, rig_to_params
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.ros import outputs
from sphstereo_ros.ros.outputs import OUTPUTS


def test_each_record_has_its_topic_and_switch_in_the_schema_and_no_switch_is_left_over():
    for key, o in OUTPUTS.items():
        assert o.key == key
        assert schema.spec(f'topics.{key}').change == 'fixed', key
        if o.switch is not None:
            switch = schema.spec(o.switch)
            assert switch.kind == 'bool' and switch.default is False, key
        assert o.frame in (outputs.RECT, outputs.CAM0, outputs.RECT1, outputs.SCAN)
        for settings in (node_config({}), node_config({'points.color': True})):
            assert set(o.needs_of(settings)) <= set(outputs.NEEDS)
        assert o.what and callable(o.build)
    publish = {s.name for s in schema.specs_in('') if s.name.startswith('publish_')}
    assert publish == {o.switch for o in OUTPUTS.values() if o.switch}
    assert [o for o in OUTPUTS.values() if o.switch is None] == [OUTPUTS['disparity']]


def test_switches_give_the_outputs_and_the_pipeline_needs():
    default = node_config({})
    assert outputs.switched_on(default) == (OUTPUTS['disparity'],)
    assert outputs.pipeline_needs(default) == {'with_erp': False, 'with_range': False}
    assert outputs.pipeline_needs(node_config({'publish_points': True})) == {
        'with_erp': False, 'with_range': True}
    assert outputs.pipeline_needs(node_config({'publish_erp': True})) == {
        'with_erp': True, 'with_range': False}
    every = node_config({o.switch: True for o in OUTPUTS.values() if o.switch})
    assert outputs.switched_on(every) == tuple(OUTPUTS.values())
    assert outputs.pipeline_needs(every) == {'with_erp': True, 'with_range': True}


def test_prepared_once_per_pipeline_for_the_outputs_switched_on():
    rig = make_rig(fisheye_size=160, erp_size=(64, 64))
    params = {**rig_to_params(rig), 'depth': {'min_range_m': 2.0}}
    pipeline = StereoPipeline.from_config(pipeline_config(params))
    assert set(outputs.prepare(pipeline, node_config({}))) == {'disparity'}
    prepared = outputs.prepare(pipeline, node_config({'publish_points': True,
                                                      'publish_disparity_colour': True}))
    assert set(prepared) == {'disparity', 'points', 'disparity_colour'}
    bound = math.asin(rig.baseline / 2.0) * rig.erp.f_alpha  # the disparity at 2 m
    assert prepared['disparity']['max_disparity'] == pytest.approx(bound, rel=1e-9)
    assert prepared['disparity_colour'] == pytest.approx(bound, rel=1e-9)
    rays = np.stack(prepared['points'], axis=-1)  # x, y, z planes
    assert rays.shape == (64, 64, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-6)


def test_the_topics_table_has_one_row_per_record():
    table = outputs.markdown_table()
    for o in OUTPUTS.values():
        rows = [r for r in table.splitlines() if r.startswith(f'| `{outputs.default_topic(o)}` |')]
        assert len(rows) == 1, o.key
        assert f'`{outputs.message_type(o.message)}`' in rows[0]
        assert (f'`{o.switch}`' if o.switch else 'always') in rows[0]
    assert outputs.message_type(OUTPUTS['disparity'].message) == 'stereo_msgs/DisparityImage'
