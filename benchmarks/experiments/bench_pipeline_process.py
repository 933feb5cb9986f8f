"""The pipeline in the calling thread against the pipeline in a child process
(``sphstereo_ros.pipeline_process.PipelineProcess``, the node's ``worker_process``), with
the caller's process otherwise idle and with GIL-heavy work beside it.

Reproduces docs/benchmarks.md, "Interleaved runs: the node against the bare pipeline
around it" (the worker_process experiment).

For each case in turn (``--repeats`` times, alternating) the pipeline of ``--params``
(with ``--set`` options) runs on the fisheye pair ``sim_node`` renders for that rig, for
``--seconds``, while the calling process also runs one of:

- nothing;
- a pure-Python busy thread (holds the GIL whenever it runs);
- a numpy thread converting 3 MB images at ``--numpy-hz`` (what image callbacks do:
  short GIL-holding steps around copies).

Reported: frames per second of each (path, load) pair. Compare rows of one run only; the
machine's speed drifts between runs.

Usage (from the checkout):
    .venv/bin/python benchmarks/experiments/bench_pipeline_process.py [--seconds 10] [--repeats 2]
        [--params config/left_right.yaml] [--set flow.dis.finest_scale=1 ...]
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def busy_python(stop: threading.Event) -> None:
    x = 0
    while not stop.is_set():
        for i in range(1000):
            x += i * i


def numpy_images(stop: threading.Event, rate_hz: float) -> None:
    source = np.random.default_rng(0).integers(0, 255, (1024, 1024, 3), np.uint8)
    period = 1.0 / rate_hz
    while not stop.wait(period):
        image = np.frombuffer(source.tobytes(), np.uint8).reshape(source.shape)
        image[..., ::-1].copy()


def rate(pipeline, images, seconds: float) -> float:
    pipeline(*images)
    frames, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        pipeline(*images)
        frames += 1
    return frames / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--params', type=Path, default=ROOT / 'config' / 'left_right.yaml')
    parser.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--repeats', type=int, default=2)
    parser.add_argument('--numpy-hz', type=float, default=60.0)
    args = parser.parse_args()
    from sphstereo_ros.config import pipeline_config
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    from sphstereo_ros.params import load_params_file
    from sphstereo_ros.pipeline_process import PipelineProcess
    from sphstereo_ros.ros.sim_node import render
    flat = {**load_params_file(args.params),
            **{k: yaml.safe_load(v) for k, v in (s.split('=', 1) for s in args.set)}}
    config = pipeline_config(flat)
    rendered = render(config.rig, scene='room', seed=0, supersampling=1,
                      with_gt=False)
    images = (rendered.image0, rendered.image1)
    loads = {'none': None, 'busy Python thread': busy_python,
             f'numpy images at {args.numpy_hz:g} Hz': lambda s: numpy_images(s, args.numpy_hz)}
    with PipelineProcess(config, with_erp=True, with_range=True) as child:
        paths = {'thread': StereoPipeline.from_config(config), 'process': child}
        rows = {(p, l): [] for l in loads for p in paths}
        for _ in range(args.repeats):
            for load_name, load in loads.items():
                for path_name, pipeline in paths.items():
                    stop = threading.Event()
                    thread = (threading.Thread(target=load, args=(stop,), daemon=True)
                              if load else None)
                    if thread:
                        thread.start()
                    try:
                        rows[(path_name, load_name)].append(rate(pipeline, images,
                                                                 args.seconds))
                    finally:
                        stop.set()
                        if thread:
                            thread.join()
    print(f'{args.params.name} {args.set}: frames per second, {args.repeats} runs each')
    for (path_name, load_name), rates in rows.items():
        print(f'{path_name:8s} {load_name:28s} ' + ' '.join(f'{r:6.2f}' for r in rates))


if __name__ == '__main__':
    main()
