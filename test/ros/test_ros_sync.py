"""Tests of sphstereo_ros.ros.sync.StereoSync."""
import random
import threading

import pytest
from builtin_interfaces.msg import Time

from sphstereo_ros.ros.sync import StereoSync, stamp_to_ns

MS = 1_000_000
PERIOD = 33 * MS


def feed(sync, events):
    """Add (cam, stamp_ns, payload) events in order; return all pairs as payload tuples."""
    return [(p.payload0, p.payload1) for e in events for p in sync.add(*e)]


def stream(cam, frames, offset_ns=0, jitter_ns=0, seed=0):
    rng = random.Random(seed * 2 + cam)
    return [(cam, PERIOD * (k + 1) + offset_ns + rng.randint(-jitter_ns, jitter_ns), (cam, k))
            for k in frames]


def interleave(a, b, seed):
    """A random merge of two sequences that keeps each one's order."""
    rng, a, b, out = random.Random(seed), list(a), list(b), []
    while a or b:
        source = a if (a and (not b or rng.random() < 0.5)) else b
        out.append(source.pop(0))
    return out


def test_stamp_to_ns():
    assert stamp_to_ns(Time(sec=3, nanosec=250)) == 3_000_000_250


def test_exact_pairs_identical_stamps_with_interleaved_arrival():
    cam0, cam1 = stream(0, range(20)), stream(1, range(20))
    sync = StereoSync()
    pairs = feed(sync, [e for couple in zip(cam0, cam1) for e in couple])
    assert pairs == [((0, k), (1, k)) for k in range(20)]
    stats = sync.stats
    assert stats.pairs == 20 and stats.dropped == (0, 0) and stats.queued == (0, 0)


def test_exact_pairs_when_one_camera_lags_and_frames_are_missing():
    cam0 = stream(0, [k for k in range(30) if k != 7])
    cam1 = stream(1, [k for k in range(30) if k not in (12, 13)])
    sync = StereoSync(queue_size=10)
    # cam1 arrives four frames behind cam0
    pairs = feed(sync, cam0[:4] + [e for couple in zip(cam1, cam0[4:]) for e in couple]
                 + cam1[len(cam0) - 4:])
    expected = [k for k in range(30) if k not in (7, 12, 13)]
    assert pairs == [((0, k), (1, k)) for k in expected]
    assert sync.stats.dropped == (2, 1) and sync.stats.queued == (0, 0)


def test_approximate_pairs_jittered_stamps_frame_by_frame():
    cam0 = stream(0, range(40), jitter_ns=2 * MS, seed=1)
    cam1 = stream(1, [k for k in range(40) if k != 17], offset_ns=1 * MS, jitter_ns=2 * MS,
                  seed=1)
    sync = StereoSync(approximate=True, tolerance_s=0.006, queue_size=40)
    pairs = feed(sync, interleave(cam0, cam1, seed=3))
    assert pairs == [((0, k), (1, k)) for k in range(39) if k != 17]
    # frame 39 waits for a later message of the camera with the earlier stamp
    stats = sync.stats
    assert stats.queued == (1, 1) and stats.dropped == (1, 0) and stats.pairs == 38


@pytest.mark.parametrize('seed', range(5))
def test_approximate_properties_hold_and_do_not_depend_on_arrival_order(seed):
    rng = random.Random(seed)
    cam0 = stream(0, [k for k in range(60) if rng.random() > 0.1], jitter_ns=9 * MS, seed=seed)
    cam1 = stream(1, [k for k in range(60) if rng.random() > 0.1], jitter_ns=9 * MS, seed=seed)
    results = []
    for order in range(3):
        sync = StereoSync(approximate=True, tolerance_s=0.010, queue_size=100)
        results.append([(p.stamp0_ns, p.stamp1_ns) for e in interleave(cam0, cam1, order)
                        for p in sync.add(*e)])
        stats = sync.stats
        for cam, events in ((0, cam0), (1, cam1)):
            assert stats.pairs + stats.dropped[cam] + stats.queued[cam] == len(events)
    assert results[0] == results[1] == results[2]
    stamps = results[0]
    assert all(abs(a - b) <= 10 * MS for a, b in stamps)
    for cam in (0, 1):  # increasing, hence never reused
        assert all(x[cam] < y[cam] for x, y in zip(stamps, stamps[1:]))


def test_approximate_prefers_the_closer_later_message():
    sync = StereoSync(approximate=True, tolerance_s=0.005)
    assert feed(sync, [(0, 100 * MS, 'a'), (1, 104 * MS, 'b')]) == []
    # 'a' is dropped for the closer 'c'; 'c' waits until no closer cam0 stamp can come
    assert feed(sync, [(0, 103 * MS, 'c')]) == []
    assert sync.stats.dropped == (1, 0)
    assert feed(sync, [(0, 136 * MS, 'e')]) == [('c', 'b')]


def test_approximate_one_late_message_settles_two_pairs():
    sync = StereoSync(approximate=True, tolerance_s=0.005)
    events = [(0, 100 * MS, 'a0'), (1, 102 * MS, 'b0'), (1, 131 * MS, 'b1'),
              (1, 165 * MS, 'b2')]
    assert feed(sync, events) == []
    assert feed(sync, [(0, 132 * MS, 'a1')]) == [('a0', 'b0'), ('a1', 'b1')]
    assert sync.stats.queued == (0, 1)


def test_stamps_outside_tolerance_are_never_paired():
    sync = StereoSync(approximate=True, tolerance_s=0.002)
    assert feed(sync, [(0, 100 * MS, 'a'), (1, 103 * MS, 'b'), (0, 106 * MS, 'c'),
                       (1, 109 * MS, 'd'), (0, 112 * MS, 'e')]) == []
    assert sync.stats.dropped == (2, 2) and sync.stats.queued == (1, 0)


@pytest.mark.parametrize('approximate', [False, True])
def test_silent_camera_keeps_memory_bounded(approximate):
    sync = StereoSync(approximate=approximate, tolerance_s=0.001, queue_size=5)
    feed(sync, stream(0, range(100)))
    assert sync.stats.queued == (5, 0) and sync.stats.dropped == (95, 0)
    assert feed(sync, stream(1, [97])) == [((0, 97), (1, 97))]
    assert sync.stats.dropped == (97, 0) and sync.stats.queued == (2, 0)


def test_stamps_going_backwards_are_dropped_and_counted():
    sync = StereoSync()
    events = [(0, 200, 'a'), (0, 150, 'old'), (0, 200, 'same'), (1, 150, 'x'), (1, 200, 'b')]
    assert feed(sync, events) == [('a', 'b')]
    assert sync.stats.backwards == (2, 0) and sync.stats.dropped == (0, 1)


def test_zero_stamps_are_dropped_and_counted():
    sync = StereoSync()
    assert feed(sync, [(0, 0, 'a'), (1, 0, 'b'), (1, -5, 'c'), (0, 10, 'd'), (1, 10, 'e')]) == [
        ('d', 'e')]
    assert sync.stats.zero_stamps == (1, 2) and sync.stats.backwards == (0, 0)


def test_burst_after_burst_keeps_the_newest_pairs():
    sync = StereoSync(queue_size=10)
    pairs = feed(sync, stream(0, range(200)) + stream(1, range(200)))
    assert pairs == [((0, k), (1, k)) for k in range(190, 200)]
    assert sync.stats.dropped == (190, 190)


def test_burst_of_200_pairs_from_two_threads():
    sync = StereoSync(queue_size=256)
    results, start = [[], []], threading.Barrier(2)

    def publish(cam):
        start.wait()
        for event in stream(cam, range(200)):
            results[cam].extend(sync.add(*event))

    threads = [threading.Thread(target=publish, args=(cam,)) for cam in (0, 1)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    pairs = sorted(results[0] + results[1], key=lambda p: p.stamp0_ns)
    assert [(p.payload0, p.payload1) for p in pairs] == [((0, k), (1, k)) for k in range(200)]
    assert sync.stats.pairs == 200 and sync.stats.queued == (0, 0)


def test_reset_forgets_stamps_and_counts_queued_as_dropped():
    sync = StereoSync()
    feed(sync, [(0, 500, 'a'), (0, 600, 'b')])
    sync.reset()
    assert sync.stats.dropped == (2, 0)
    assert feed(sync, [(0, 100, 'c'), (1, 100, 'd')]) == [('c', 'd')]


@pytest.mark.parametrize('kwargs, words', [
    (dict(tolerance_s=-0.1), 'tolerance_s must be'),
    (dict(tolerance_s=float('nan')), 'tolerance_s must be'),
    (dict(queue_size=0), 'queue_size must be'),
    (dict(queue_size=2.5), 'queue_size must be'),
])
def test_bad_construction_is_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        StereoSync(**kwargs)


@pytest.mark.parametrize('cam, stamp, words', [
    (2, 10, 'cam must be 0 or 1, got 2'), (True, 10, 'cam must be'),
    (0, 1.5, 'stamp_ns must be an integer, got float'),
])
def test_bad_add_is_refused(cam, stamp, words):
    with pytest.raises(ValueError, match=words):
        StereoSync().add(cam, stamp, None)
