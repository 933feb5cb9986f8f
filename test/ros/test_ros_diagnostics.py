"""Tests of sphstereo_ros.ros.diagnostics with an explicit clock (no sleeping)."""
import threading

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.serialization import deserialize_message, serialize_message

from sphstereo_ros.ros.diagnostics import LatencyWindow, Limits, PipelineMonitor, RateWindow
from sphstereo_ros.ros.sync import SyncStats

START = 100.0
STEP = 0.125  # 8 Hz, exact in binary so window edges are exact


def values_of(status):
    return {kv.key: kv.value for kv in status.values}


def test_rate_window_counts_the_sliding_window():
    window = RateWindow(window_s=1.0, start_s=0.0)
    for k in range(5):  # 0 .. 0.5 s
        window.tick(k * STEP)
    early = window.snapshot(0.5)
    assert (early.events_in_window, early.duration_s, early.rate_hz) == (5, 0.5, 10.0)
    for k in range(5, 25):  # up to 3.0 s
        window.tick(k * STEP)
    steady = window.snapshot(3.0)
    assert (steady.events_in_window, steady.events_total, steady.duration_s) == (8, 25, 1.0)
    assert steady.rate_hz == 8.0
    assert window.snapshot(10.0).rate_hz == 0.0 and window.snapshot(10.0).events_total == 25


def test_rate_window_is_thread_safe():
    window = RateWindow(window_s=1e9, start_s=0.0)
    threads = [threading.Thread(target=lambda: [window.tick(1.0) for _ in range(2000)])
               for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    assert window.snapshot(1.0).events_total == 8000


def test_latency_window_keeps_the_last_samples():
    window = LatencyWindow(size=10)
    assert window.snapshot() is None
    for value in range(1, 21):
        window.add(value)
    stats = window.snapshot()  # samples 11 .. 20
    assert (stats.count, stats.last, stats.min, stats.max) == (10, 20, 11, 20)
    assert stats.mean == 15.5 and stats.p50 == 15.5
    assert stats.p95 == pytest.approx(11 + 0.95 * 9)  # linear interpolation between ranks


@pytest.mark.parametrize('make, words', [
    (lambda: RateWindow(window_s=0.0, start_s=0.0), 'window_s must be'),
    (lambda: LatencyWindow(size=0), 'size must be'),
    (lambda: Limits(stale_s=-1.0), 'stale_s must be'),
    (lambda: Limits(expected_rate_hz=float('nan')), 'expected_rate_hz must be'),
])
def test_bad_arguments_are_refused(make, words):
    with pytest.raises(ValueError, match=words):
        make()


def running_monitor(*, latency_s=0.05, orthogonal_px=0.2, frame_every=1, **limits):
    """A monitor fed 8 Hz pairs from START to START + 5 s; every n-th pair published."""
    monitor = PipelineMonitor(node_name='disparity_node', hardware_id='rig_front',
                              device='cpu', backend='dis', start_s=START,
                              limits=Limits(**({'stale_s': 2.0} | limits)))
    for k in range(1, 41):
        now = START + k * STEP
        monitor.pair_received(now_s=now, stamp_s=now - (0.0625 if k % 2 else 0.125))
        if k % frame_every == 0:
            monitor.frame_published(now_s=now, stamp_s=now - latency_s,
                                    stage_times_s={'remap': 0.0025, 'flow': 0.03125},
                                    orthogonal_median_px=orthogonal_px)
    return monitor


def diagnose(monitor, now_s=START + 5.0, sync=None):
    array = monitor.to_diagnostics(now_s=now_s, stamp=Time(sec=105), sync=sync)
    assert isinstance(array, DiagnosticArray) and array.header.stamp.sec == 105
    return array.status


def test_healthy_pipeline_reports_ok_with_frequency_and_timestamp_keys():
    sync = SyncStats(pairs=40, dropped=(1, 2), backwards=(0, 3), zero_stamps=(4, 0),
                     queued=(0, 1))
    monitor = running_monitor(expected_rate_hz=8.0, max_latency_s=0.1, max_orthogonal_px=0.5)
    monitor.rejected('encoding')
    monitor.rejected('encoding')
    monitor.pair_replaced()
    pairs, output = diagnose(monitor, sync=sync)
    assert [s.name for s in (pairs, output)] == ['disparity_node: input pairs',
                                                 'disparity_node: disparity output']
    assert pairs.hardware_id == output.hardware_id == 'rig_front'
    assert pairs.level == output.level == DiagnosticStatus.OK
    got = values_of(pairs)
    assert {k: got[k] for k in ('Events in window', 'Events since startup',
                                'Duration of window (s)', 'Actual frequency (Hz)')} == {
        'Events in window': '40', 'Events since startup': '40',
        'Duration of window (s)': '5.000000', 'Actual frequency (Hz)': '8.000000'}
    assert (got['Earliest timestamp delay:'], got['Latest timestamp delay:']) == (
        '0.062500', '0.125000')
    assert got['Time since last pair (s)'] == '0.000000'
    assert (got['Pairs matched'], got['Dropped unpaired cam1'], got['Stamps backwards cam1'],
            got['Zero stamps cam0'], got['Rejected: encoding']) == ('40', '2', '3', '4', '2')
    got = values_of(output)
    assert got['Target frequency (Hz)'] == got['Actual frequency (Hz)'] == '8.000000'
    assert got['Latency p95 (s)'] == got['Latency max (s)'] == '0.050000'
    assert got['Stage remap mean (s)'] == '0.002500' and got['Stage flow p95 (s)'] == '0.031250'
    assert got['Orthogonal residual p50 (px)'] == '0.200000'
    assert (got['Pairs replaced unprocessed'], got['Device'], got['Backend']) == ('1', 'cpu', 'dis')


def test_the_last_frames_pixel_shares_are_reported_per_rule():
    monitor = running_monitor()
    _, output = diagnose(monitor)
    assert not any(key.startswith('Pixels') for key in values_of(output))  # none given yet
    monitor.frame_published(now_s=START + 5.0, stamp_s=START + 4.9, stage_times_s={},
                            pixels={'valid': 61.25, 'occluded': 20.5, 'ambiguous': 3.0,
                                    'low_confidence': 10.0})
    monitor.frame_published(now_s=START + 5.0, stamp_s=START + 4.95, stage_times_s={},
                            pixels={'valid': 50.0, 'occluded': 25.0})
    got = values_of(diagnose(monitor)[1])
    pixels = {k: v for k, v in got.items() if k.startswith('Pixels')}
    assert pixels == {'Pixels valid (%)': '50.000000',
                      'Pixels rejected: occluded (%)': '25.000000'}  # the last frame's


def test_low_output_rate_warns():
    _, output = diagnose(running_monitor(frame_every=2, expected_rate_hz=6.0))
    assert output.level == DiagnosticStatus.WARN
    assert output.message == 'Rate 4.00 Hz below 6.00 Hz'
    _, output = diagnose(running_monitor(frame_every=2, expected_rate_hz=4.0))
    assert output.level == DiagnosticStatus.OK


def test_latency_and_orthogonal_residual_warn_together():
    _, output = diagnose(running_monitor(latency_s=0.25, orthogonal_px=1.5, max_latency_s=0.2,
                                         max_orthogonal_px=1.0))
    assert output.level == DiagnosticStatus.WARN
    assert output.message == ('P95 latency 0.250 s above 0.200 s; '
                              'Orthogonal residual 1.50 px above 1.00 px (calibration?)')


def test_checks_switched_off_by_zero_limits():
    _, output = diagnose(running_monitor(latency_s=9.0, orthogonal_px=50.0, frame_every=40))
    assert output.level == DiagnosticStatus.OK and 'Target frequency (Hz)' not in values_of(output)


def test_no_pair_for_stale_s_is_an_error():
    monitor = running_monitor()
    pairs, _ = diagnose(monitor, now_s=START + 6.5)
    assert pairs.level == DiagnosticStatus.OK and pairs.message == 'Pairs arriving'
    pairs, _ = diagnose(monitor, now_s=START + 7.5)
    assert pairs.level == DiagnosticStatus.ERROR and pairs.message == 'No stereo pair for 2.5 s'
    # the 5 s window (102.5, 107.5] still holds the pairs of the last 2.5 s
    assert values_of(pairs)['Events in window'] == '20'


def test_stamps_ahead_of_the_clock_warn_until_they_leave_the_window():
    monitor = running_monitor()
    monitor.pair_received(now_s=START + 5.0, stamp_s=START + 5.5)  # within the 1 s
    pairs, _ = diagnose(monitor)
    assert pairs.level == DiagnosticStatus.OK
    monitor.pair_received(now_s=START + 5.0, stamp_s=2.0 ** 31)  # a stamp of 2038
    pairs, _ = diagnose(monitor)
    assert pairs.level == DiagnosticStatus.WARN
    assert pairs.message.startswith("Stamps up to 2.15e+09 s ahead of this node's clock")
    for k in range(1, 101):  # the delay window holds the last 100 samples
        monitor.pair_received(now_s=START + 5.0 + k * STEP, stamp_s=START + 5.0 + k * STEP)
    pairs, _ = diagnose(monitor, now_s=START + 5.0 + 100 * STEP)
    assert pairs.level == DiagnosticStatus.OK and pairs.message == 'Pairs arriving'


def test_no_pair_since_start_up():
    monitor = PipelineMonitor(node_name='n', hardware_id='h', device='cpu', backend='dis',
                              start_s=START, limits=Limits(stale_s=2.0))
    pairs, output = diagnose(monitor, now_s=START + 1.0)
    assert pairs.level == DiagnosticStatus.OK
    assert values_of(output)['Latency p95 (s)'] == 'nan'
    pairs, _ = diagnose(monitor, now_s=START + 3.0)
    assert pairs.level == DiagnosticStatus.ERROR
    assert pairs.message == 'No stereo pair for 3.0 s since start-up'


def test_pairs_that_never_become_disparity_are_an_error():
    """Pairs keep arriving but every one is refused (no CameraInfo yet, a pipeline
    error): the output status says so instead of 'Publishing disparity'."""
    monitor = PipelineMonitor(node_name='n', hardware_id='h', device='cpu', backend='dis',
                              start_s=START, limits=Limits(stale_s=2.0))
    for k in range(1, 41):
        monitor.pair_received(now_s=START + k * STEP, stamp_s=START + k * STEP)
        monitor.rejected('no camera_info')
    monitor.rejected('size')
    pairs, output = diagnose(monitor, now_s=START + 1.5)
    assert pairs.level == output.level == DiagnosticStatus.OK
    pairs, output = diagnose(monitor)
    assert pairs.level == DiagnosticStatus.OK
    assert output.level == DiagnosticStatus.ERROR
    assert output.message == ('Pairs arrive but no disparity for 5.0 s since start-up; '
                              'most rejected: no camera_info (40)')
    assert values_of(output)['Time since last disparity (s)'] == '5.000000'
    # published again: OK at once
    monitor.frame_published(now_s=START + 5.0, stamp_s=START + 4.9, stage_times_s={})
    _, output = diagnose(monitor)
    assert output.level == DiagnosticStatus.OK and output.message == 'Publishing disparity'


def test_no_disparity_without_input_is_a_warning_beside_the_input_error():
    monitor = running_monitor()  # pairs and frames up to START + 5 s
    pairs, output = diagnose(monitor, now_s=START + 7.5)
    assert pairs.level == DiagnosticStatus.ERROR
    assert output.level == DiagnosticStatus.WARN
    assert output.message == 'No disparity for 2.5 s: no input'


def test_diagnostic_array_survives_serialisation():
    array = running_monitor(expected_rate_hz=10.0).to_diagnostics(now_s=START + 5.0,
                                                                  stamp=Time(sec=1))
    back = deserialize_message(serialize_message(array), DiagnosticArray)
    assert [s.level for s in back.status] == [DiagnosticStatus.OK, DiagnosticStatus.WARN]
    assert values_of(back.status[1]) == values_of(array.status[1])


def test_restart_counts_silence_and_rates_from_the_new_start():
    """Simulated time: the clock began (or went back) at START + 100 s."""
    monitor = running_monitor()  # pairs and frames up to START + 5 s
    monitor.pair_received(now_s=START + 5.0, stamp_s=START + 60.0)  # the old time line
    later = START + 100.0
    counted = values_of(diagnose(monitor, now_s=START + 5.0)[0])['Events since startup']
    assert int(counted) > 0
    monitor.restart(later)
    pairs, output = diagnose(monitor, now_s=later + 1.0)
    assert pairs.level == output.level == DiagnosticStatus.OK
    assert values_of(pairs)['Time since last pair (s)'] == '1.000000'
    assert values_of(pairs)['Events in window'] == '0'
    assert values_of(pairs)['Events since startup'] == counted  # counts go on
    assert values_of(output)['Latency p95 (s)'] == '0.050000'  # samples are kept
    assert values_of(pairs)['Earliest timestamp delay:'] == 'nan'  # delays start again
    pairs, _ = diagnose(monitor, now_s=later + 3.0)
    assert pairs.level == DiagnosticStatus.ERROR
    assert pairs.message == 'No stereo pair for 3.0 s since start-up'


def test_idle_is_ok_on_every_status_and_says_why_then_clocks_start_again():
    monitor = running_monitor(expected_rate_hz=6.0, stale_s=2.0)
    monitor.set_idle('no subscriber on any output', START + 5.0)
    pairs, output = diagnose(monitor, now_s=START + 60.0)  # long silent, but nobody asked
    assert pairs.level == output.level == DiagnosticStatus.OK
    assert pairs.message == 'Idle: no subscriber on any output; no input taken'
    assert output.message == 'Idle: no subscriber on any output; nothing computed'
    assert monitor.idle == 'no subscriber on any output'
    monitor.set_idle(None, START + 60.0)
    assert monitor.idle is None
    pairs, output = diagnose(monitor, now_s=START + 61.0)  # silence counts from waking
    assert pairs.level == DiagnosticStatus.OK and output.message != 'Publishing disparity'
    pairs, _ = diagnose(monitor, now_s=START + 63.0)
    assert pairs.level == DiagnosticStatus.ERROR  # stale_s after waking: an error again


def test_the_output_rate_is_none_until_a_window_has_passed():
    monitor = running_monitor(frame_every=2)
    assert monitor.output_rate_hz(START + 4.0) is None  # within the first window
    assert monitor.output_rate_hz(START + 5.0) == pytest.approx(4.0)


def test_limits_and_names_set_while_running_apply_to_the_next_array():
    monitor = running_monitor(frame_every=2, expected_rate_hz=4.0)
    _, output = diagnose(monitor)
    assert output.level == DiagnosticStatus.OK
    monitor.set_limits(Limits(expected_rate_hz=6.0, stale_s=2.0), backend='sgbm',
                       device='cpu', hardware_id='rig_rear')
    _, output = diagnose(monitor)
    assert output.level == DiagnosticStatus.WARN and output.hardware_id == 'rig_rear'
    assert values_of(output)['Backend'] == 'sgbm'
