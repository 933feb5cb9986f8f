"""Small, reproducible grid search for the default CPU path (DIS + EACS) on the standard benchmark.

Reproduces docs/accuracy.md, "How the defaults were chosen" (the DIS and EACS
defaults of sphstereo_ros/schema.py).

    .venv/bin/python benchmarks/experiments/tune_dis.py [--frames N] [--rounds 2] [--max-cpu-seconds 0.2]
                                            [--json tune.json]

Runs on `std512_left_right` and `std512_top_bottom` (generated into the benchmark cache on
first use, see `sphstereo_ros.synthetic.benchmark`). Each frame is rectified once with the
pipeline's own maps; then every DIS configuration computes the forward and the backward
flow once, and every EACS setting (consistency check off or at a threshold, negative
tolerance) is scored on those flows with the functions `sphstereo eval` uses
(`select_disparity`, `score_frame`, `mean_metrics`), so one flow computation serves all
EACS settings.

Search: coordinate descent from OpenCV's medium preset at full resolution. For each factor
in `FACTORS` in turn, every value is tried with the others fixed, and the best replaces the
current value if it improves the objective by more than 1 % (`TIE`); `--rounds` passes over
all factors.

Objective (smaller is better), for the targets MAE <= 0.15 px, D1-all <= 0.5 %,
density >= 98 %: each figure as a multiple of what the target allows (MAE / 0.15,
D1-all / 0.5, invalid share / 2 %), the worst of the three, and the worst of the two
orientations. Below 1 on both orientations means every target is met.

Speed: configurations whose processor time per frame (rectification + flow, one or two
directions + EACS; the fastest frame, summed over threads) exceeds --max-cpu-seconds are
ruled out (0: no limit). Processor time is used rather than wall-clock time because it
hardly changes with other load on the machine, so the search gives the same choice on a
busy machine. OpenCV runs DIS on both cores, so on an idle two-core machine the wall-clock
time is about half the processor time: the 0.2 s limit is about 0.1 s per frame, and
still 0.2 s with the other core busy (a robot runs more than this node).
`benchmarks/bench_accuracy.py --speed` reports the wall-clock figures of the result. The
accuracy figures are deterministic.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from sphstereo_ros.cli.evaluate import score_frame  # noqa: E402
from sphstereo_ros.config import DisConfig, FlowConfig, PipelineConfig  # noqa: E402
from sphstereo_ros.disparity.eacs import select_disparity  # noqa: E402
from sphstereo_ros.disparity.flow.base import backend_from_config  # noqa: E402
from sphstereo_ros.disparity.metrics import mean_metrics  # noqa: E402
from sphstereo_ros.disparity.pipeline import StereoPipeline  # noqa: E402
from sphstereo_ros.synthetic.benchmark import benchmark_dataset  # noqa: E402
from sphstereo_ros.synthetic.reader import Dataset  # noqa: E402

BENCHMARKS = ('std512_left_right', 'std512_top_bottom')
TARGETS = {'MAE': 0.15, 'D1_all': 0.5, 'invalid': 2.0}
START = {'preset': 'medium', 'finest_scale': 0}
TIE = 0.01
#: (option of DisFlow, values tried), in search order.
FACTORS = (
    ('preset', ('ultrafast', 'fast', 'medium')),
    ('finest_scale', (0, 1)),
    ('patch_size', (6, 8, 12)),
    ('patch_stride', (2, 3, 4)),
    ('gradient_descent_iterations', (12, 25, 50)),
    ('variational_refinement_iterations', (0, 5, 10)),
    ('variational_refinement_alpha', (5.0, 10.0, 20.0, 40.0)),
    ('variational_refinement_gamma', (0.0, 10.0, 20.0)),
    ('variational_refinement_delta', (2.0, 5.0, 10.0)),
    ('use_mean_normalization', (True, False)),
    ('match_brightness', (False, True)),
    ('blur_sigma', (0.0, 0.7, 1.5)),
)
#: EACS settings scored on every flow: consistency threshold (None = check off) x
#: negative tolerance, pixels.
CONSISTENCY = (None, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0)
NEGATIVE_TOLERANCE = (0.5, 1.0)


class Bench:
    """The rectified frames of one benchmark and the pipeline that made them."""

    def __init__(self, name: str, frames: int | None):
        dataset = Dataset(benchmark_dataset(name))
        self.name = name
        self.pipeline = StereoPipeline.from_config(PipelineConfig(rig=dataset.rig))
        count = len(dataset) if frames is None else min(frames, len(dataset))
        self.frames, self.pairs, self.rectify_s = [], [], []
        for index in range(count):
            frame = dataset.read_frame(index)
            start = time.process_time()
            self.pairs.append(self.pipeline.rectify(frame.image0, frame.image1))
            self.rectify_s.append(time.process_time() - start)
            self.frames.append(frame)

    def evaluate(self, options: dict) -> dict:
        """{(consistency, negative_tolerance): (mean metrics, seconds per frame)}."""
        backend = backend_from_config(FlowConfig(dis=DisConfig(**options)))
        axis = self.pipeline.rig.erp.disparity_axis
        in_view = self.pipeline.maps.valid
        scores = {key: [] for key in _settings()}
        seconds = {key: [] for key in scores}
        clock = time.process_time
        for frame, (erp0, erp1), rectify_s in zip(self.frames, self.pairs, self.rectify_s):
            start = clock()
            forward = backend(erp0, erp1)
            forward_s = clock() - start
            start = clock()
            backward = backend.backward(erp0, erp1)
            backward_s = clock() - start
            for check, tolerance in scores:
                start = clock()
                result = select_disparity(forward, axis=axis, in_view=in_view,
                                          backward_flow=None if check is None else backward,
                                          consistency_px=1.0 if check is None else check,
                                          negative_tolerance_px=tolerance)
                eacs_s = clock() - start
                flow_s = forward_s + (0.0 if check is None else backward_s)
                scores[(check, tolerance)].append(score_frame(result, frame))
                seconds[(check, tolerance)].append(rectify_s + flow_s + eacs_s)
        # The fastest frame: every frame has the same size and DIS a fixed amount of work.
        return {key: (mean_metrics(scores[key]), float(np.min(seconds[key])))
                for key in scores}


def _settings():
    return [(c, t) for c in CONSISTENCY for t in NEGATIVE_TOLERANCE]


def shortfall(metrics: dict) -> float:
    """The worst of MAE / 0.15, D1-all / 0.5 and invalid share / 2 % (1 = on target)."""
    return max(metrics['MAE'] / TARGETS['MAE'], metrics['D1_all'] / TARGETS['D1_all'],
               (100.0 - metrics['density']) / TARGETS['invalid'])


class Search:
    """Cached evaluations of DIS options on every benchmark, and the best EACS setting."""

    def __init__(self, benches, max_cpu_seconds: float):
        self.benches, self.max_seconds = benches, max_cpu_seconds
        self.cache, self.rows = {}, []

    def best(self, options: dict):
        """(objective, eacs setting, {bench: (metrics, seconds)}) of the best EACS setting."""
        key = tuple(sorted(options.items()))
        if key not in self.cache:
            per_bench = {b.name: b.evaluate(options) for b in self.benches}
            candidates = []
            for setting in _settings():
                figures = {name: results[setting] for name, results in per_bench.items()}
                slow = self.max_seconds > 0 and max(s for _, s in figures.values()) > \
                    self.max_seconds
                objective = np.inf if slow else max(shortfall(m) for m, _ in figures.values())
                candidates.append((objective, setting, figures))
                self.rows.append(_row(options, setting, figures, objective))
            self.cache[key] = min(candidates, key=lambda c: c[0])
            _print_best(options, *self.cache[key])
        return self.cache[key]

    def run(self, rounds: int) -> tuple[dict, tuple]:
        options = dict(START)
        for _ in range(rounds):
            for name, values in FACTORS:
                current = self.best(options)[0]
                tried = {value: self.best({**options, name: value}) for value in values}
                choice = min(tried, key=lambda v: tried[v][0])
                # A change must beat the current value by more than TIE; else it is noise
                # between near-equal settings and the current (preset's) value stays.
                if tried[choice][0] < current * (1.0 - TIE):
                    options[name] = choice
        return options, self.best(options)


def _row(options, setting, figures, objective) -> dict:
    return {'options': options, 'consistency_px': setting[0],
            'negative_tolerance_px': setting[1], 'objective': objective,
            **{name: {**{k: metrics[k] for k in ('MAE', 'D1_all', 'density', 'px1')},
                      'seconds': seconds} for name, (metrics, seconds) in figures.items()}}


def _print_best(options, objective, setting, figures) -> None:
    cells = [f'{name[7:]}: MAE {m["MAE"]:.3f} D1 {m["D1_all"]:.2f} dens {m["density"]:.1f} '
             f'{1e3 * s:.0f} ms cpu' for name, (m, s) in figures.items()]
    print(f'{objective:7.2f}  check {setting[0]} neg {setting[1]}  {" | ".join(cells)}  '
          f'{options}', flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--frames', type=int, help='first N frames of each benchmark')
    parser.add_argument('--rounds', type=int, default=2, help='passes over the factors')
    parser.add_argument('--max-cpu-seconds', type=float, default=0.2,
                        help='processor time limit per 512 x 512 frame; 0 = none')
    parser.add_argument('--json', help='write every evaluated row and the choice here')
    args = parser.parse_args(argv)
    benches = [Bench(name, args.frames) for name in BENCHMARKS]
    search = Search(benches, args.max_cpu_seconds)
    options, (objective, setting, figures) = search.run(args.rounds)
    print('\nchoice: flow.dis options', options)
    print(f'        eacs.consistency_check {setting[0] is not None}, eacs.consistency_px '
          f'{setting[0]}, eacs.negative_tolerance_px {setting[1]}; objective {objective:.2f}')
    if args.json:
        Path(args.json).write_text(json.dumps(
            {'choice': {'flow.dis': options, 'consistency_px': setting[0],
                        'negative_tolerance_px': setting[1], 'objective': objective},
             'rows': search.rows}, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
