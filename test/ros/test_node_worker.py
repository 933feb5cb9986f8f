"""The latest-wins slot and the worker thread of disparity_node (no ROS involved)."""
import threading
import time

from sphstereo_ros.ros.worker import LatestSlot, Worker


def test_slot_keeps_the_latest_item_and_counts_replacements():
    slot = LatestSlot()
    assert slot.put('a') is False
    assert slot.put('b') is True and slot.put('c') is True
    assert slot.take(0.0) == (True, 'c') and slot.replaced == 2
    start = time.monotonic()
    assert slot.take(0.05) == (False, None)
    assert 0.04 < time.monotonic() - start < 1.0


def test_close_wakes_a_waiting_take_and_refuses_later_items():
    slot = LatestSlot()
    results = []
    thread = threading.Thread(target=lambda: results.append(slot.take(10.0)))
    thread.start()
    time.sleep(0.05)
    start = time.monotonic()
    slot.close()
    thread.join(2.0)
    assert results == [(False, None)] and time.monotonic() - start < 0.5
    assert slot.put('late') is False and slot.take(0.0) == (False, None)


def _wait(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.005)
    return predicate()


def test_worker_under_load_processes_the_newest_and_drops_the_rest():
    slot, done = LatestSlot(), []

    def process(item):
        time.sleep(0.02)
        done.append(item)
    worker = Worker(slot=slot, process=process, on_error=None, name='test_worker')
    worker.start()
    try:
        for item in range(50):
            slot.put(item)
            time.sleep(0.001)
        assert _wait(lambda: done and done[-1] == 49)
        assert len(done) < 50 and done == sorted(done)
        assert len(done) + slot.replaced == 50  # every item either processed or counted
    finally:
        assert worker.stop(timeout_s=1.0)


def test_an_exception_is_reported_and_the_worker_goes_on():
    slot, done, errors = LatestSlot(), [], []

    def process(item):
        if item == 'bad':
            raise RuntimeError('frame failed')
        done.append(item)
    worker = Worker(slot=slot, process=process,
                    on_error=lambda item, exc: errors.append((item, str(exc))))
    worker.start()
    try:
        slot.put('bad')
        assert _wait(lambda: errors)
        slot.put('good')
        assert _wait(lambda: done)
        assert errors == [('bad', 'frame failed')] and done == ['good'] and worker.alive
    finally:
        worker.stop()


def test_stop_is_quick_when_idle_and_bounded_when_busy():
    idle = Worker(slot=LatestSlot(), process=lambda item: None, on_error=None)
    idle.start()
    start = time.monotonic()
    assert idle.stop(timeout_s=1.0) and time.monotonic() - start < 0.5
    slot, started = LatestSlot(), threading.Event()

    def slow(item):
        started.set()
        time.sleep(0.6)
    busy = Worker(slot=slot, process=slow, on_error=None)
    busy.start()
    slot.put('long frame')
    assert started.wait(2.0)
    start = time.monotonic()
    assert busy.stop(timeout_s=0.1) is False  # still finishing its frame ...
    assert time.monotonic() - start < 0.5
    assert _wait(lambda: not busy.alive, 2.0)  # ... and then ends by itself
    assert Worker(slot=LatestSlot(), process=None, on_error=None).stop() is True  # never started
