"""What DIS can reach on the standard benchmark: started from the truth, started from
SGBM, and fused with SGBM.

Reproduces docs/accuracy.md, "What DIS can reach".

    .venv/bin/python benchmarks/experiments/dis_limits.py [--frames N]

On `std512_left_right` and `std512_top_bottom`, every frame is rectified with the
pipeline's maps and scored as `sphstereo eval` scores (`disparity_metrics`: ground truth
finite and not sky, occluded pixels count). Printed per row and orientation: MAE px,
D1-all %, density %, for all frames and for each scene kind (room, outdoor, lowtex).

Rows:

- default: the pipeline's DIS (forward and backward) and EACS with the 3 px check;
- default, no check: the forward flow alone;
- truth -> DIS: DIS's forward flow when OpenCV's DIS is given the ground-truth flow as
  its initial flow (``calc(I0, I1, flow)`` with a flow of the right size uses it), no
  check: how far DIS's own matching moves away from the right answer;
- truth -> DIS, finest level only: the same with the pyramid cut to the finest level
  (coarsest scale 0), so the truth is refined only where it is: DIS's drift from it;
- SGBM -> DIS: DIS's forward and backward flows started from the default's with their
  channel along the axis replaced by SGBM's (96 px search) where SGBM has a match, then
  the 3 px check;
- SGBM -> DIS where textured: the same, seeding only where the image has texture along
  the epipolar lines (``textured``: mean squared gradient above ``TEXTURE``);
- DIS + SGBM: the default's disparity, marked invalid where SGBM (valid) disagrees with
  it by more than 1 px.

Ground truth and SGBM enter only as starting points or as a second opinion, never as a
result; the truth rows are bounds, not methods.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from sphstereo_ros.config import PipelineConfig  # noqa: E402
from sphstereo_ros.disparity.eacs import select_disparity  # noqa: E402
from sphstereo_ros.disparity.flow.sgbm import SgbmFlow  # noqa: E402
from sphstereo_ros.disparity.metrics import disparity_metrics, mean_metrics  # noqa: E402
from sphstereo_ros.disparity.pipeline import StereoPipeline  # noqa: E402
from sphstereo_ros.synthetic.benchmark import benchmark_dataset  # noqa: E402
from sphstereo_ros.synthetic.dataset import scene_kinds  # noqa: E402
from sphstereo_ros.synthetic.reader import Dataset  # noqa: E402

BENCHMARKS = ('std512_left_right', 'std512_top_bottom')
KINDS = scene_kinds('mixed')
#: Gradient energy below which SGBM does not seed DIS (the `lowtex` floors are below it).
TEXTURE = 50.0


def cv_dis(backend, coarsest: int | None = None):
    """A cv2.DISOpticalFlow with the backend's options (and its coarsest level)."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    for option, value in backend.params.items():
        if option != 'backward_finest_scale':
            getattr(dis, 'set' + ''.join(w.capitalize() for w in option.split('_')))(value)
    if coarsest is not None:
        dis.setCoarsestScale(coarsest)
    return dis


def truth_flow(truth: np.ndarray, axis: int) -> np.ndarray:
    flow = np.zeros(truth.shape + (2,), np.float32)
    flow[..., axis] = -np.nan_to_num(truth)
    return flow


def seeded(flow: np.ndarray, seed: np.ndarray, axis: int, where=None) -> np.ndarray:
    """``flow`` with its channel along the axis replaced by ``seed``'s where finite (and
    ``where`` is True, if given)."""
    out = flow.copy()
    known = np.isfinite(seed[..., axis]) & (True if where is None else where)
    out[..., axis] = np.where(known, seed[..., axis], flow[..., axis])
    return np.ascontiguousarray(out)


def textured(grey: np.ndarray, axis: int, threshold: float = TEXTURE, k: int = 9):
    """True where the mean squared grey-level gradient along the epipolar axis (3 x 3
    Sobel, over k x k pixels) exceeds ``threshold``."""
    gradient = cv2.Sobel(grey.astype(np.float32), cv2.CV_32F, int(axis == 0), int(axis == 1),
                         ksize=3)
    return cv2.boxFilter(gradient * gradient, -1, (k, k)) > threshold


def rows_of(pipeline, frame, sgbm):
    """row name -> (disparity with NaN invalid) for one frame."""
    axis, in_view = pipeline.rig.erp.disparity_axis, pipeline.maps.valid
    backend = pipeline.backend
    erp0, erp1 = pipeline.rectify(frame.image0, frame.image1)
    grey0, grey1 = backend.prepare(erp0, erp1)

    def eacs(forward, backward=None):
        return select_disparity(forward, axis=axis, in_view=in_view, backward_flow=backward,
                                consistency_px=pipeline.eacs.consistency_px,
                                negative_tolerance_px=pipeline.eacs.negative_tolerance_px
                                ).disparity
    forward, backward = backend.forward_backward(erp0, erp1)
    sgbm_forward, sgbm_backward = sgbm.forward_backward(erp0, erp1)
    sgbm_disparity = eacs(sgbm_forward, sgbm_backward)
    default = eacs(forward, backward)
    dis, finest_only = cv_dis(backend), cv_dis(backend, coarsest=0)
    pairs = ((grey0, grey1, forward, sgbm_forward), (grey1, grey0, backward, sgbm_backward))
    from_sgbm = [np.asarray(dis.calc(a, b, seeded(flow, seed, axis))) for a, b, flow, seed in
                 pairs]
    from_textured = [np.asarray(dis.calc(a, b, seeded(flow, seed, axis, textured(a, axis))))
                     for a, b, flow, seed in pairs]
    disagree = np.abs(np.nan_to_num(default) - np.nan_to_num(sgbm_disparity)) > 1.0
    return {
        'default': default,
        'default, no check': eacs(forward),
        'truth -> DIS': eacs(np.asarray(dis.calc(grey0, grey1, truth_flow(frame.disparity,
                                                                          axis)))),
        'truth -> DIS, finest level only': eacs(np.asarray(finest_only.calc(
            grey0, grey1, truth_flow(frame.disparity, axis)))),
        'SGBM -> DIS': eacs(*from_sgbm),
        'SGBM -> DIS where textured': eacs(*from_textured),
        'DIS + SGBM': np.where(np.isfinite(sgbm_disparity) & disagree, np.nan, default),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--frames', type=int, help='first N frames of each benchmark')
    args = parser.parse_args(argv)
    scores = {}
    for name in BENCHMARKS:
        dataset = Dataset(benchmark_dataset(name))
        pipeline = StereoPipeline.from_config(PipelineConfig(rig=dataset.rig))
        sgbm = SgbmFlow(axis=pipeline.rig.erp.disparity_axis, num_disparities=96)
        count = len(dataset) if args.frames is None else min(args.frames, len(dataset))
        for index in range(count):
            frame = dataset.read_frame(index)
            scored = np.isfinite(frame.disparity)
            if frame.sky is not None:
                scored &= ~frame.sky
            for row, disparity in rows_of(pipeline, frame, sgbm).items():
                scores.setdefault(row, {}).setdefault(name, []).append(
                    (KINDS[index % len(KINDS)],
                     disparity_metrics(disparity, frame.disparity, scored)))
            print(f'{name} frame {index} done', file=sys.stderr, flush=True)

    def cell(items):
        m = mean_metrics([s for _, s in items])
        return f"{m['MAE']:.3f} / {m['D1_all']:.2f} / {m['density']:.1f}"
    print('row | ' + ' | '.join(f'{n[7:]}: all; ' + '; '.join(KINDS) for n in BENCHMARKS)
          + '  (MAE px / D1-all % / density %)')
    for row, by_name in scores.items():
        cells = []
        for name in BENCHMARKS:
            items = by_name[name]
            cells.append(cell(items) + '; ' + '; '.join(
                cell([i for i in items if i[0] == kind]) for kind in KINDS))
        print(f'{row} | ' + ' | '.join(cells), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
