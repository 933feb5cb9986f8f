"""The pipeline in a process of its own, fed through shared memory.

:class:`PipelineProcess` is called like the pipeline it wraps (``result = p(image0,
image1)``, the same :class:`~sphstereo_ros.disparity.pipeline.PipelineResult`), but the pipeline
is built and runs in a child process (``multiprocessing``, spawned). The caller copies the
two images into a shared-memory segment and waits on a pipe, which releases the GIL; the
child computes with an interpreter of its own and writes the result arrays into a
segment of its own, which the caller copies out. A process that takes many large messages
(a ROS node's executor thread holds the GIL while rclpy converts each one) then no longer
slows the pipeline's Python steps, at the price of about one copy of the input pair and
one of the result per frame.

The child ends when the caller calls :meth:`PipelineProcess.close` or goes away (its pipe
closes); it ignores SIGINT, so a Ctrl-C aimed at the caller's process group does not kill it
in the middle of a frame. If the child dies (killed, out of memory), the call in progress
raises :class:`PipelineProcessError` and the next call starts a new child.

Nothing here imports rclpy: the ROS node uses it (``worker_process``), and it is tested
without ROS.
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import signal
import threading
from multiprocessing import shared_memory
from types import SimpleNamespace
from typing import Mapping

import numpy as np

from .config import PipelineConfig
from .disparity.pipeline import PipelineResult, check_pair
from .params import ConfigError

#: Seconds to wait for the child to build its pipeline (RAFT weights, CUDA start-up).
START_TIMEOUT_S = 300.0
_ARRAY_FIELDS = tuple(f.name for f in dataclasses.fields(PipelineResult))


class PipelineProcessError(RuntimeError):
    """The child process ended or failed outside the pipeline's own checks."""


def _layout(arrays: Mapping[str, np.ndarray]) -> tuple[list, int]:
    """[(name, offset, shape, dtype str)], total bytes; offsets aligned to 64 bytes."""
    out, offset = [], 0
    for name, array in arrays.items():
        out.append((name, offset, array.shape, array.dtype.str))
        offset += -(-array.nbytes // 64) * 64
    return out, offset


def _views(buffer, layout) -> dict:
    return {name: np.ndarray(shape, dtype=np.dtype(dtype), buffer=buffer, offset=offset)
            for name, offset, shape, dtype in layout}


def _write(segment: shared_memory.SharedMemory, arrays: Mapping[str, np.ndarray]) -> list:
    """Copy ``arrays`` into ``segment`` (large enough); their layout. No view of the
    segment outlives the call, so the segment can always be closed."""
    layout, _ = _layout(arrays)
    for key, view in _views(segment.buf, layout).items():
        np.copyto(view, arrays[key])
    return layout


def _read(segment: shared_memory.SharedMemory, layout) -> dict:
    """Copies of the arrays ``layout`` describes in ``segment``."""
    return {key: view.copy() for key, view in _views(segment.buf, layout).items()}


class _Segment:
    """A shared-memory segment that grows (is replaced) when a frame needs more."""

    def __init__(self):
        self.shm: shared_memory.SharedMemory | None = None

    def fit(self, nbytes: int) -> bool:
        """Make room for ``nbytes``; True when the segment was replaced (new name)."""
        if self.shm is not None and self.shm.size >= nbytes:
            return False
        self.release()
        self.shm = shared_memory.SharedMemory(create=True, size=max(nbytes, 1))
        return True

    def release(self) -> None:
        if self.shm is not None:
            self.shm.close()
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
            self.shm = None


def _serve(conn, config: PipelineConfig, needs: dict) -> None:
    """Child process: build the pipeline, then answer ``run`` / ``rebuild`` / ``stop``;
    end quietly when the caller has gone (a Ctrl-C while the pipeline was being built, or
    the node stopping while a frame computed)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _answer(conn, config, needs)
    except (BrokenPipeError, ConnectionResetError, EOFError):
        pass


def _answer(conn, config: PipelineConfig, needs: dict) -> None:
    from .pipelines import make_pipeline, rebuilt_pipeline
    try:
        pipeline = make_pipeline(config, **needs)
    except Exception as exc:  # reported to the caller, which raises it there
        conn.send(('error', type(exc).__name__, str(exc)))
        return
    conn.send(('ready', _describe(pipeline)))
    images, out = None, _Segment()
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):  # the caller has gone
                return
            kind = message[0]
            if kind == 'stop':
                return
            try:
                if kind == 'rebuild':
                    pipeline = rebuilt_pipeline(pipeline, message[1], **needs)
                    conn.send(('ready', _describe(pipeline)))
                    continue
                _, name, layout = message
                if images is None or images.name != name:
                    if images is not None:
                        images.close()
                    images = shared_memory.SharedMemory(name=name)
                result = _run(pipeline, images, layout)
                # the search's answer stays in the child: no output reads it
                left_out = ('search',) + (() if needs['with_erp'] else ('erp0', 'erp1')) + \
                    (() if needs['with_range'] else ('range_m',))
                arrays = {k: getattr(result, k) for k in _ARRAY_FIELDS
                          if k not in left_out and isinstance(getattr(result, k), np.ndarray)}
                scalars = {k: None if k in left_out else getattr(result, k)
                           for k in _ARRAY_FIELDS if k not in arrays}
                out.fit(_layout(arrays)[1])
                conn.send(('ok', out.shm.name, _write(out.shm, arrays), scalars))
            except Exception as exc:
                conn.send(('error', type(exc).__name__, str(exc)))
    finally:
        if images is not None:
            images.close()
        out.release()


def _run(pipeline, images: shared_memory.SharedMemory, layout):
    """The pipeline on the pair in ``images``; the views into it end with the call (also
    when the pipeline raises), so the segment can be closed when the caller replaces it."""
    views = _views(images.buf, layout)
    return pipeline(views['image0'], views['image1'])


def _describe(pipeline) -> dict:
    """What the caller needs to know of the child's pipeline (all picklable)."""
    return {'rig': pipeline.rig, 'valid': pipeline.maps.valid,
            'min_range_m': pipeline.min_range_m, 'max_range_m': pipeline.max_range_m,
            'backend_name': pipeline.backend.name,
            'device': pipeline.backend.device, 'kind': type(pipeline).__name__}


class PipelineProcess:
    """A pipeline (``pipelines.make_pipeline(config, **needs)``) computing in a child process.

    Attributes (read from the child's pipeline): ``rig``, ``min_range_m``, ``max_range_m``,
    ``maps.valid``, ``backend.name``, ``backend.device``, ``kind`` (the class name of the
    child's pipeline).

    ``with_erp`` / ``with_range``: whether results carry ``erp0`` / ``erp1`` and
    ``range_m`` (None otherwise: less to copy per frame); also passed to
    ``make_pipeline`` (the device path then leaves them out of its work too).

    Raises (at construction): ConfigError for parameters the pipeline refuses (the
    child's message), PipelineProcessError when the child cannot start.
    """

    def __init__(self, config: PipelineConfig, *, with_erp: bool = True,
                 with_range: bool = True):
        self._config, self._needs = config, {'with_erp': bool(with_erp),
                                                   'with_range': bool(with_range)}
        self._context = multiprocessing.get_context('spawn')
        self._lock = threading.Lock()  # one call at a time
        self._images = _Segment()
        self._out: shared_memory.SharedMemory | None = None
        self._process = self._conn = None
        self._pending = False
        self._start()

    # -- the child ------------------------------------------------------------------------

    def _start(self) -> None:
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_serve, args=(child, self._config, self._needs),
                                        name='sphstereo-pipeline', daemon=True)
        process.start()
        child.close()
        self._process, self._conn = process, parent
        try:
            self._adopt(self._reply(START_TIMEOUT_S))
        except BaseException:  # a pipeline the child could not build: it has ended
            self._kill()
            raise

    def _send(self, message) -> None:
        try:
            self._conn.send(message)
        except (OSError, AttributeError):  # the child has gone (AttributeError: closed)
            code = self._kill()
            raise PipelineProcessError(f'the pipeline process ended (exit code {code})') \
                from None

    def _reply(self, timeout_s: float | None = None):
        try:
            if timeout_s is not None and not self._conn.poll(timeout_s):
                self._kill()
                raise PipelineProcessError(f'the pipeline process did not answer within '
                                           f'{timeout_s:g} s')
            message = self._conn.recv()
        except (EOFError, OSError, AttributeError):
            code = self._kill()
            raise PipelineProcessError(f'the pipeline process ended (exit code {code})') \
                from None
        if message[0] == 'error':
            _, kind, text = message
            if kind == 'ConfigError':
                raise ConfigError(text)
            if kind == 'ValueError':
                raise ValueError(text)
            raise PipelineProcessError(f'{kind} in the pipeline process: {text}')
        return message

    def _adopt(self, message) -> None:
        info = message[1]
        self.rig, self.min_range_m, self.kind = info['rig'], info['min_range_m'], info['kind']
        self.max_range_m = info['max_range_m']
        self.maps = SimpleNamespace(valid=info['valid'])
        self.backend = SimpleNamespace(name=info['backend_name'], device=info['device'])

    def _kill(self) -> int | None:
        """End the child however it is; its exit code (None if it would not end)."""
        process, self._process = self._process, None
        self._pending = False
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if process is None:
            return None
        process.join(0.5)
        if process.is_alive():
            process.kill()
            process.join(2.0)
        if self._out is not None:  # the child's result segment: a killed child left it
            self._out.close()
            try:
                self._out.unlink()
            except FileNotFoundError:  # the child freed it on its way out
                pass
            self._out = None
        return process.exitcode

    @property
    def pid(self) -> int | None:
        """The child's process id (None between a crash and the next call)."""
        return self._process.pid if self._process is not None else None

    # -- the pipeline's interface ---------------------------------------------------------

    def check_images(self, image0: np.ndarray, image1: np.ndarray) -> None:
        """``ValueError`` unless both images are uint8 and of their camera's size."""
        check_pair(self.rig, image0, image1)

    def __call__(self, image0: np.ndarray, image1: np.ndarray) -> PipelineResult:
        """The child's pipeline on one fisheye pair: :meth:`submit`, then :meth:`collect`."""
        with self._lock:
            self._submit(image0, image1)
            return self._collect()

    def submit(self, image0: np.ndarray, image1: np.ndarray) -> None:
        """Start the child on a pair and return at once (the images are copied); the
        caller can do other work, then :meth:`collect` the result. One pair at a time.

        Raises RuntimeError while a submitted pair has not been collected.
        """
        with self._lock:
            self._submit(image0, image1)

    def collect(self) -> PipelineResult:
        """The result of the pair :meth:`submit` started (waits for it; the arrays are the
        caller's copies). Fields the construction's ``with_erp`` / ``with_range`` leave
        out (``erp0``, ``erp1``; ``range_m``) are None.

        Raises the child's ValueError for a pair the pipeline refuses,
        PipelineProcessError when the child ended, RuntimeError with nothing submitted.
        """
        with self._lock:
            return self._collect()

    @property
    def pending(self) -> bool:
        """True between :meth:`submit` and :meth:`collect`."""
        return self._pending

    def _submit(self, image0, image1) -> None:
        if self._pending:
            raise RuntimeError('a submitted pair has not been collected yet')
        if self._process is None:
            self._start()
        arrays = {'image0': np.asarray(image0), 'image1': np.asarray(image1)}
        self._images.fit(_layout(arrays)[1])
        layout = _write(self._images.shm, arrays)
        self._send(('run', self._images.shm.name, layout))
        self._pending = True

    def _collect(self) -> PipelineResult:
        if not self._pending:
            raise RuntimeError('nothing submitted to collect')
        self._pending = False
        _, name, out_layout, scalars = self._reply()
        if self._out is None or self._out.name != name:
            if self._out is not None:
                self._out.close()
            self._out = shared_memory.SharedMemory(name=name)
        return PipelineResult(**_read(self._out, out_layout), **scalars)

    def rebuild(self, config: PipelineConfig) -> 'PipelineProcess':
        """The child's pipeline rebuilt for ``config`` (another rig: the host path keeps its
        backend, as ``StereoPipeline.with_rig``); returns self, with the new attributes.

        Raises ConfigError / ValueError for a rig the pipeline refuses; the old pipeline
        then stays in use.
        """
        with self._lock:
            if self._pending:
                raise RuntimeError('a submitted pair has not been collected yet')
            if self._process is None:
                self._start()
            self._send(('rebuild', config))
            self._adopt(self._reply())
            self._config = config
            return self

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the child (it finishes a frame in progress) and free the shared memory."""
        if self._conn is not None:
            try:
                self._conn.send(('stop',))
            except OSError:
                pass
        if self._process is not None:
            self._process.join(timeout_s)
        self._kill()
        self._images.release()

    def __enter__(self) -> 'PipelineProcess':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
