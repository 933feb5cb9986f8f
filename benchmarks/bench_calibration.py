"""Self-calibration on the standard benchmark: cam1 turned by 0.3-1.0 degrees about all
three axes at once, then refined from three frames (docs/calibration.md).

    .venv/bin/python benchmarks/bench_calibration.py [--cases 3] [--frames 3]
        [--json out.json] [--picture docs/calibration_orthogonal.jpg] [--online]

For each orientation (std512_left_right, std512_top_bottom) and each seeded disturbance it
prints the rotation error left after the refinement (degrees), the time it took, and the
MAE / D1-all over all nine frames with the true, the disturbed and the refined rig (the
default DIS pipeline, scored against the ground truth as ``sphstereo eval`` scores).
``--picture`` writes the orthogonal flow of one frame before and after (blue -1 px, white
0, red +1 px; black invalid). ``--online`` runs disparity_node's online tracker
(``calibration.online``, its default settings) on the benchmark frames in turn, as the
node's worker does, and prints after how many frames a correction was applied, the MAE
per frame against the true rig's, and the tracker's share of the frame time.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sphstereo_ros.calibration.refine import calibrate  # noqa: E402
from sphstereo_ros.calibration.rotation import rotation_log, turn_cam1  # noqa: E402
from sphstereo_ros.disparity.flow.base import make_backend  # noqa: E402
from sphstereo_ros.cli.evaluate import score_frame  # noqa: E402
from sphstereo_ros.disparity.metrics import mean_metrics  # noqa: E402
from sphstereo_ros.disparity.pipeline import StereoPipeline  # noqa: E402
from sphstereo_ros.synthetic.benchmark import benchmark_dataset  # noqa: E402
from sphstereo_ros.synthetic.reader import Dataset  # noqa: E402


def disturbances(count: int, seed: int = 7):
    """Turns with every axis between 0.3 and 1.0 degrees, random signs."""
    rng = np.random.default_rng(seed)
    return [rng.uniform(0.3, 1.0, 3) * rng.choice([-1.0, 1.0], 3) for _ in range(count)]


def scores(rig, frames) -> dict:
    """Mean metrics of the default pipeline with ``rig``, scored as ``sphstereo eval``
    scores (``cli.evaluate.score_frame``: ground-truth pixels that are not sky)."""
    pipeline = StereoPipeline(rig=rig, backend=make_backend('dis'))
    return mean_metrics([score_frame(pipeline(f.image0, f.image1), f) for f in frames])


def orthogonal_picture(rig, frame) -> np.ndarray:
    result = StereoPipeline(rig=rig, backend=make_backend('dis'))(frame.image0, frame.image1)
    across = np.clip(np.nan_to_num(result.orthogonal), -1.0, 1.0)
    blue, red = np.clip(-across, 0, 1), np.clip(across, 0, 1)
    bgr = np.stack([1 - red, 1 - np.maximum(red, blue), 1 - blue], axis=-1)  # B, G, R
    image = (bgr * 255).astype(np.uint8)
    image[~np.isfinite(result.orthogonal)] = 0
    return image


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=3)
    parser.add_argument('--frames', type=int, default=3, help='frames used to calibrate')
    parser.add_argument('--json')
    parser.add_argument('--picture')
    parser.add_argument('--online', action='store_true')
    parser.add_argument('--online-frames', type=int, default=40)
    args = parser.parse_args(argv)
    if args.online:
        return online(args)
    rows, pictures = [], []
    for orientation in ('left_right', 'top_bottom'):
        name = f'std512_{orientation}'
        data = Dataset(benchmark_dataset(name))
        frames = [data.read_frame(i) for i in range(len(data))]
        pairs = [(f.image0, f.image1) for f in frames[:args.frames]]
        true = data.rig
        reference = scores(true, frames)
        for case, degrees in enumerate(disturbances(args.cases)):
            wrong = turn_cam1(true, degrees)
            start = time.perf_counter()
            found = calibrate(wrong, pairs, backend=make_backend('dis'))
            seconds = time.perf_counter() - start
            left = np.degrees(rotation_log(found.rig.rotation @ true.rotation.T))
            before, after = scores(wrong, frames), scores(found.rig, frames)
            rows.append({'benchmark': name, 'disturbance_deg': [round(float(v), 3)
                                                                for v in degrees],
                         'remaining_deg': [float(v) for v in left],
                         'remaining_norm_deg': float(np.linalg.norm(left)),
                         'sigma_deg': [float(v) for v in found.sigma_deg],
                         'seconds': seconds, 'fits': found.iterations,
                         'residual_before_px': found.residual_before_px,
                         'residual_after_px': found.residual_after_px,
                         'MAE_true': reference['MAE'], 'MAE_disturbed': before['MAE'],
                         'MAE_refined': after['MAE'], 'D1_true': reference['D1_all'],
                         'D1_disturbed': before['D1_all'], 'D1_refined': after['D1_all']})
            row = rows[-1]
            print(f"| {name} | {' '.join(f'{v:+.2f}' for v in degrees)} | "
                  f"{row['remaining_norm_deg']:.4f} | {seconds:.1f} | "
                  f"{row['residual_before_px']:.3f} -> {row['residual_after_px']:.3f} | "
                  f"{row['MAE_true']:.3f} / {row['MAE_disturbed']:.3f} / "
                  f"{row['MAE_refined']:.3f} | {row['D1_true']:.2f} / "
                  f"{row['D1_disturbed']:.2f} / {row['D1_refined']:.2f} |", flush=True)
            if case == 0 and args.picture:
                pictures.append(np.hstack([orthogonal_picture(wrong, frames[0]),
                                           np.full((frames[0].disparity.shape[0], 8, 3), 255,
                                                   np.uint8),
                                           orthogonal_picture(found.rig, frames[0])]))
    if args.picture:
        picture = np.vstack(pictures)
        picture = cv2.resize(picture, (picture.shape[1] // 2, picture.shape[0] // 2),
                             interpolation=cv2.INTER_AREA)
        cv2.imwrite(args.picture, picture, [cv2.IMWRITE_JPEG_QUALITY, 85])
        print(f'wrote {args.picture}')
    if args.json:
        Path(args.json).write_text(json.dumps({'rows': rows}, indent=2) + '\n')
        print(f'wrote {args.json}')
    worst = max(row['remaining_norm_deg'] for row in rows)
    ratio = max(row['MAE_refined'] / row['MAE_true'] for row in rows)
    print(f'worst remaining rotation {worst:.4f} deg; worst MAE refined / true {ratio:.3f}')
    return 0


def online(args) -> int:
    from sphstereo_ros.config import NodeConfig, PipelineConfig
    from sphstereo_ros.ros.online_calibration import CalibrationTracker
    for orientation in ('left_right', 'top_bottom'):
        name = f'std512_{orientation}'
        data = Dataset(benchmark_dataset(name))
        frames = [data.read_frame(i) for i in range(len(data))]
        true = data.rig
        truth_mae = [score_frame(StereoPipeline(rig=true, backend=make_backend('dis'))(
            f.image0, f.image1), f)['MAE'] for f in frames]
        wrong = turn_cam1(true, disturbances(1)[0])
        pipeline = StereoPipeline(rig=wrong, backend=make_backend('dis'))
        config = PipelineConfig(rig=wrong)
        tracker = CalibrationTracker(NodeConfig().calibration, wrong, needs={})
        frame_s = tracker_s = 0.0
        applied = []
        for k in range(int(args.online_frames)):
            ready = tracker.take_ready()
            if ready is not None:
                pipeline, config = ready
                applied.append(k)
            frame = frames[k % len(frames)]
            start = time.perf_counter()
            result = pipeline(frame.image0, frame.image1)
            middle = time.perf_counter()
            tracker.observe(pipeline, config, result)
            end = time.perf_counter()
            frame_s, tracker_s = frame_s + middle - start, tracker_s + end - middle
            ratio = score_frame(result, frame)['MAE'] / truth_mae[k % len(frames)]
            left = np.degrees(rotation_log(pipeline.rig.rotation @ true.rotation.T))
            print(f'{name} frame {k}: MAE / true-rig MAE {ratio:.3f}, rotation error '
                  f'{np.linalg.norm(left):.4f} deg', flush=True)
            tracker.wait_built(30.0)
        print(f'{name}: corrections applied before frames {applied}; tracker '
              f'{100 * tracker_s / frame_s:.1f} % of the frame time')
    return 0


if __name__ == '__main__':
    sys.exit(main())
