"""Setting disparity_node's parameters while it runs (``ros2 param set``, the
SetParameters service, rqt_reconfigure): docs/node.md, "Live tuning".

A parameter of change class ``frame`` or ``rebuild`` may be set; ``fixed`` ones are
read-only (rclpy refuses them, and their descriptions say why). The one rule, enforced
here:

- every value is checked against the schema as at start-up, a value that is not set
  (``NOT_SET``, which rclpy would take as "delete the parameter") and a string with a NUL
  included, with the schema's one-line reasons;
- the pipeline a change needs is built in the calling (executor) thread while the worker
  goes on publishing with the old one; any exception while preparing (a rig the values
  make invalid, no memory for the maps) refuses the change with one line and leaves the
  running configuration as it was;
- everything (settings, pipeline, publishers, calibration tracker, image sizes) is
  swapped at once between two frames, at once when no frame is being computed (frames
  or not), else as that frame ends: no output is computed with half of a change;
- a publisher the worker may still use is never destroyed before the swap, and no
  publisher is destroyed while lazy work counts subscribers (both under the publish
  lock); lazy work counts the subscribers of a change's new outputs too.

Each swap is a new configuration generation, shown on /diagnostics.
"""
from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass

import numpy as np

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from ..config import node_config, pipeline_config
from ..params import ConfigError
from ..pipeline_process import PipelineProcess
from ..pipelines import make_pipeline
from ..schema import BY_NAME, FIXED
from . import node_params
from .diagnostics import Limits


@dataclass(frozen=True)
class Pending:
    """A checked change, ready to be swapped in between two frames (by the thread that
    set it when no frame is computed, else by the worker as the frame ends).

    ``kept``: the running pipeline the change keeps (None when it built one); ``original``:
    the parameters' rig, which a learned correction is reported against."""

    values: dict
    settings: object
    config: object
    state: object
    outputs: dict
    tracker: object
    generation: int
    kept: object = None
    original: object = None


class LiveParameters:
    """The parameter callbacks of disparity_node (a mixin of ``DisparityNode``)."""

    def _init_live_state(self) -> None:
        """Before anything else of the node: no change pending, no frame computed."""
        self._generation, self._published_generation, self._pending = 0, 0, None
        # Held while a frame is computed and published, and while a change is swapped in.
        self._frame_lock = threading.Lock()

    def _start_live_parameters(self, values: dict) -> None:
        self._values, self._refusal = dict(values), None
        self.add_pre_set_parameters_callback(self._check_new_values)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # -- executor thread: check and prepare -----------------------------------------------

    def _check_new_values(self, parameters: list) -> list:
        """Before rclpy applies the descriptors: check each value with the schema, so that
        a refusal carries the start-up text (rclpy's range check would give its own). A
        refused value is replaced by one the descriptor takes, and the whole set is then
        refused by :meth:`_on_set_parameters`."""
        self._refusal = None
        checked = []
        for parameter in parameters:
            spec = BY_NAME.get(parameter.name)
            if spec is not None and spec.change != FIXED:
                try:
                    if parameter.type_ == Parameter.Type.NOT_SET:
                        raise ConfigError(f'parameter {spec.name}: got no value (not set), '
                                          f'expected {spec.allowed}')
                    spec.check(parameter.value)
                except ConfigError as exc:
                    self._refusal = self._refusal or str(exc)
                    stand_in = spec.default if spec.default is not None else spec.low
                    if stand_in is not None:
                        parameter = Parameter(parameter.name, value=stand_in)
            checked.append(parameter)
        return checked

    def _on_set_parameters(self, parameters: list) -> SetParametersResult:
        if self._refusal is not None:
            reason, self._refusal = self._refusal, None
            return SetParametersResult(successful=False, reason=reason)
        changes = {p.name: BY_NAME[p.name].check(p.value) for p in parameters
                   if p.name in BY_NAME}
        if not changes:
            return SetParametersResult(successful=True)  # ROS's own (use_sim_time ...)
        values = {**self._values, **changes}
        if not self._built:  # a managed node not configured: configure reads them
            self._values = values
            return SetParametersResult(successful=True)
        try:
            pending = self._prepare(values, changes)
        except Exception as exc:  # whatever it is, the running configuration stays
            return SetParametersResult(successful=False, reason=refusal_text(exc))
        with self._lock:
            replaced, self._pending = self._pending, pending
        if replaced is not None:  # a change never swapped in: its own new publishers
            with self._publish_lock:
                self._drop_unused(replaced.outputs, pending.outputs, self._outputs)
        self._values = values
        self.commit_if_free()
        return SetParametersResult(successful=True)

    def _latest(self):
        """(settings, pipeline, tracker, outputs, generation) of the newest configuration:
        a change not yet swapped in, else the one in use."""
        with self._lock:
            pending = self._pending
            if pending is not None:
                return (pending.settings, pending.state.pipeline, pending.tracker,
                        pending.outputs, pending.generation)
            return (self._settings, self._state.pipeline, self._tracker, self._outputs,
                    self._generation)

    def _prepare(self, values: dict, changes: dict) -> Pending:
        old_settings, pipeline, tracker, outputs, generation = self._latest()
        settings = node_config(values)
        config = pipeline_config(node_params.pipeline_params(values))
        # A learned correction (the running rig is not the parameters'): dropped with a
        # new pipeline, and when calibration.online goes off (docs/calibration.md).
        corrected = not isinstance(pipeline, PipelineProcess) and \
            not np.array_equal(pipeline.rig.rotation, config.rig.rotation)
        if any(name.startswith(node_params.PIPELINE_PREFIXES) for name in changes) or \
                self._needs(settings) != self._needs(old_settings) or \
                (corrected and not settings.calibration['online']):
            if isinstance(pipeline, PipelineProcess):
                raise ConfigError('with worker_process the pipeline is set at start-up; '
                                  'restart the node to change it')
            pipeline, kept, tracker = make_pipeline(config, **self._needs(settings)), None, None
            for note in getattr(pipeline, 'notes', ()):
                self.get_logger().warning(note)
        else:
            kept = pipeline
        original = config.rig
        if kept is not None and not isinstance(kept, PipelineProcess):
            # the pipeline kept carries the rig in use (a learned correction, CameraInfo's
            # intrinsics): a later rebuild from CameraInfo must start from it
            config = config.replace(rig=kept.rig)
        if tracker is None or any(name.startswith('calibration.') for name in changes):
            # reported against the parameters' rig, whatever correction is in use
            tracker = self._tracker_of(settings, original, pipeline)
        return Pending(values=values, settings=settings, config=config,
                       state=self._state_of(pipeline, settings),
                       outputs=self._outputs_for(settings, outputs), tracker=tracker,
                       generation=generation + 1, kept=kept, original=original)

    def pending_outputs(self) -> dict:
        """The publishers of a change not yet swapped in ({} if none)."""
        with self._lock:
            return dict(self._pending.outputs) if self._pending is not None else {}

    # -- swap: between two frames -----------------------------------------------------------

    def commit_if_free(self) -> None:
        """Swap in a pending change now unless a frame is being computed; the worker calls
        this too after each frame, so a change made meanwhile applies as that frame ends.
        (It loops: a change stored while another thread held the lock is not left over.)
        Nothing after destroy_node."""
        while self._pending is not None and not self._closed and \
                self._frame_lock.acquire(blocking=False):
            try:
                self._commit_pending()
            finally:
                self._frame_lock.release()

    def _commit_pending(self) -> bool:
        """Swap in a prepared change, between two frames (the frame lock held); True if
        one was."""
        with self._lock:
            pending, self._pending = self._pending, None
            if pending is None:
                return False
            pending = self._rebased(pending)
            rig = pending.state.pipeline.rig
            if pending.settings.use_camera_info and None not in self._info:
                self._info_pending = True  # the intrinsics from CameraInfo apply again
            else:  # images of the new rig's size are taken from now on
                self._sizes = [(c.width, c.height) for c in (rig.cam0, rig.cam1)]
        with self._publish_lock:
            old = self._outputs
            self._outputs = pending.outputs
            self._drop_unused(old, pending.outputs)
        self._settings, self._config, self._state = pending.settings, pending.config, \
            pending.state
        self._tracker, self._generation = pending.tracker, pending.generation
        self._hardware_id = pending.settings.hardware_id or self._full_name
        self._monitor.set_limits(Limits(expected_rate_hz=pending.settings.expected_rate_hz,
                                        max_latency_s=pending.settings.max_latency_s,
                                        max_orthogonal_px=pending.settings.max_orthogonal_px,
                                        stale_s=pending.settings.stale_s),
                                 backend=pending.state.pipeline.backend.name,
                                 device=pending.state.pipeline.backend.device,
                                 hardware_id=self._hardware_id)
        self.get_logger().info(f'configuration {pending.generation} in use')
        return True

    def _rebased(self, pending: Pending) -> Pending:
        """``pending`` for the pipeline in use now, when the change kept the running
        pipeline and the online calibration swapped a corrected one in since it was
        prepared (else the correction would be undone)."""
        running = self._state.pipeline
        if pending.kept is None or running is pending.kept:
            return pending
        tracker = pending.tracker
        if tracker is not self._tracker:  # made for the pipeline it kept: make it anew
            tracker = self._tracker_of(pending.settings, pending.original, running)
        return dataclasses.replace(
            pending, config=pending.config.replace(rig=running.rig), kept=running,
            state=self._state_of(running, pending.settings), tracker=tracker)

    def _drop_unused(self, old: dict, *keep: dict) -> None:
        """Destroy the publishers of ``old`` that none of ``keep`` has (the publish lock
        held)."""
        kept = {id(p) for outputs in keep for p in outputs.values()}
        for publisher in old.values():
            if id(publisher) not in kept:
                self.destroy_publisher(publisher)


def refusal_text(exc: BaseException) -> str:
    """The one-line reason of a refused change: the text of a ConfigError or ValueError
    as it is, the exception's type first for anything else (a MemoryError has no text of
    its own)."""
    text = ' '.join(str(exc).split())
    if isinstance(exc, (ConfigError, ValueError)) and text:
        return text
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__
