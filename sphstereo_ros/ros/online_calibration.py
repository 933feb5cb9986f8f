"""``calibration.online`` of disparity_node: cam1's rotation refined while the node runs.

The worker hands every published result to :meth:`CalibrationTracker.observe`; the
tracker keeps the matches of the last frames (sphstereo_ros.calibration.refine), fits the
turn of cam1's rays, and once the fit is confident builds the pipeline of the corrected
rig in a thread of its own. The worker picks it up between two frames
(:meth:`CalibrationTracker.take_ready`), so no frame waits for the maps and none is
lost. Then it starts again from the corrected rig, and keeps tracking.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ..calibration.refine import Degenerate, OnlineCalibration
from ..calibration.rotation import corrected_rig, correction_in_cam1, rotation_log
from ..pipelines import rebuilt_pipeline

#: Fit the held frames every this many frames: the fit and the per-frame fits of its
#: uncertainty take about 30 ms on two cores, a frame at 512 x 512 about 230 ms.
FIT_EVERY = 3


class CalibrationTracker:
    """Online refinement of cam1's rotation; thread-safe between the worker (observe,
    take_ready) and the diagnostics timer (status).

    Args:
        settings: the ``calibration`` mapping of the node's configuration.
        original: the rig of the parameter file, with the parameters set since (the
            correction is reported against it, whatever pipeline is in use).
        current: the rig of the pipeline in use (a corrected one when a correction was
            learned before); default ``original``.
        measurable: False for a backend with no flow across the baseline (SGBM): nothing
            is fitted, and the status says why.
        needs: what the rebuilt pipeline must compute (``with_erp``, ``with_range``).
        log: ``callable(text)`` for an INFO line when a correction is applied.
    """

    def __init__(self, settings, original, *, needs: dict, current=None,
                 measurable: bool = True, backend: str = '', log=None):
        self._online = OnlineCalibration(frames=int(settings['frames']),
                                         min_deg=float(settings['min_deg']))
        self._warn_deg = float(settings['warn_deg'])
        self._original, self._needs, self._log = original, needs, log or (lambda text: None)
        self._measurable, self._backend = measurable, backend
        self._lock = threading.Lock()
        self._building: threading.Thread | None = None
        self._ready = None  # (pipeline, config) of the corrected rig
        self._observed = 0
        self._applied = 0
        self._last = None  # (estimate, sigma_deg) of the latest fit
        self._fit_s = 0.0
        self._current = original if current is None else current
        self._left_out: dict = {}  # reason -> frames not held (no texture, no parallax)
        self._refused = None  # why the last full window's fit was not applied

    def observe(self, pipeline, config, result) -> None:
        """One published frame of ``pipeline`` (built from ``config``)."""
        if not self._measurable:
            return
        with self._lock:
            if self._building is not None or self._ready is not None:
                return  # the frames of the old rig no longer count
        start = time.perf_counter()
        grid = pipeline.rig.erp
        try:
            self._online.add(result, grid)
        except Degenerate as exc:  # a frame that says nothing of the rotation
            with self._lock:
                self._left_out[exc.reason] = self._left_out.get(exc.reason, 0) + 1
            return
        self._observed += 1
        deciding = self._online.full  # a window of frames since the last correction
        if self._observed % FIT_EVERY and not deciding:
            return
        fit = self._online.estimate(grid, with_spread=deciding)
        self._fit_s = time.perf_counter() - start
        if fit is None:
            if deciding:
                self._online.reset()
            return
        estimate, spread = fit
        sigma_deg = np.degrees(np.sqrt(np.diag(estimate.covariance) + spread ** 2))
        with self._lock:
            self._last = (estimate, sigma_deg, pipeline.rig)
        if not deciding:
            return
        if not self._online.confident(estimate):
            with self._lock:
                self._refused = self._online.distrust(estimate)
            self._online.reset()  # nothing to correct, or not to be trusted: a new window
            return
        with self._lock:
            self._refused = None
        # a significant correction: build the corrected pipeline meanwhile
        new_config = dataclasses.replace(config, rig=corrected_rig(pipeline.rig, estimate.phi))
        thread = threading.Thread(target=self._build, args=(pipeline, new_config),
                                  name='calibration_rebuild', daemon=True)
        with self._lock:
            self._building = thread
        self._online.reset()
        thread.start()

    def _build(self, pipeline, config) -> None:
        try:
            built = rebuilt_pipeline(pipeline, config, **self._needs)
        except Exception as exc:  # a corrected rig the pipeline refuses: keep the old one
            self._log(f'calibration: the corrected rig was refused ({exc}); kept the old one')
            built = None
        with self._lock:
            self._building = None
            self._ready = (built, config) if built is not None else None

    def take_ready(self):
        """``(pipeline, config)`` of the corrected rig once it is built, else None."""
        with self._lock:
            ready, self._ready = self._ready, None
        if ready is not None:
            self._applied += 1
            self._current = ready[1].rig
            psi = np.degrees(rotation_log(self._current.rotation
                                          @ self._original.rotation.T))
            self._log(f"calibration: cam1's rotation corrected ({self._applied} so far); "
                      'now ' + ', '.join(f'{a} {v:+.4f}' for a, v in zip('xyz', psi))
                      + " degrees about cam1's axes from the parameter file")
        return ready

    def wait_built(self, timeout_s: float) -> None:
        """Until a build in progress is done (tests, shutdown)."""
        with self._lock:
            thread = self._building
        if thread is not None:
            thread.join(timeout_s)

    def status(self, name: str, hardware_id: str) -> DiagnosticStatus:
        with self._lock:
            last = self._last
        correction = np.degrees(rotation_log(self._current.rotation
                                             @ self._original.rotation.T))
        size = float(np.linalg.norm(correction))
        values = [KeyValue(key=f'Correction {axis} (deg)', value='%f' % v)
                  for axis, v in zip('xyz', correction)]
        values += [KeyValue(key='Corrections applied', value=str(self._applied)),
                   KeyValue(key='Frames held', value=str(self._online.frames_held)),
                   KeyValue(key='Fit time (s)', value='%f' % self._fit_s)]
        with self._lock:
            left_out, refused = dict(self._left_out), self._refused
        values += [KeyValue(key=f'Frames left out: {reason}', value=str(count))
                   for reason, count in sorted(left_out.items())]
        if refused is not None:
            values.append(KeyValue(key='Last fit not applied', value=refused))
        if last is not None:
            estimate, sigma_deg, rig = last
            pending, _ = correction_in_cam1(rig, estimate.phi)
            values += [KeyValue(key=f'Pending {axis} (deg)', value='%f' % v)
                       for axis, v in zip('xyz', np.degrees(pending))]
            values += [KeyValue(key=f'Uncertainty {axis} (deg)', value='%f' % v)
                       for axis, v in zip('xyz', sigma_deg)]
            values.append(KeyValue(key='Orthogonal residual (px)',
                                   value='%f' % estimate.residual_before_px))
        level, message = DiagnosticStatus.OK, f'Tracking; corrected by {size:.4f} deg'
        if self._warn_deg > 0 and size > self._warn_deg:
            level = DiagnosticStatus.WARN
            message = (f"cam1's rotation corrected by {size:.3f} deg, more than "
                       f'calibration.warn_deg {self._warn_deg:g}: the rig moved or its '
                       'parameter file is off (sphstereo calibrate writes a refined one)')
        if not self._measurable:
            level = DiagnosticStatus.WARN
            message = (f'flow.backend {self._backend!r} measures no flow across the baseline: '
                       "cam1's rotation is not refined (use dis or raft)")
        if not math.isfinite(size):
            level = DiagnosticStatus.ERROR
        return DiagnosticStatus(name=name, hardware_id=hardware_id, level=level,
                                message=message, values=values)
