"""What reading an image file costs the real-time path, as JSON: CPU ms per frame of `pico_dist.infer.frames.read_frame`
(OpenCV's PNG decoder, RGB out) on one thread, over the TEST images of the demo set (or a small synthetic one).

    python benchmarks/frame_decoding.py [--passes 3] [--out benchmarks/results/frame_decoding.json]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
from _results import write_result
from latency import ROOT, demo_data

from pico_dist.infer.frames import image_files, read_frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=3, help="passes over the files; the fastest is kept")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "frame_decoding.json"))
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        files = image_files(demo_data(Path(tmp)) / "LND" / "TEST" / "image")
        shape = read_frame(files[0]).rgb.shape
        per_pass = []
        for _ in range(args.passes):
            start = time.thread_time()
            for f in files:
                read_frame(f)
            per_pass.append((time.thread_time() - start) / len(files))
    write_result(
        {
            "frames": len(files),
            "frame_shape": list(shape),
            "cpu_ms_per_frame": 1e3 * min(per_pass),
            "cpu_ms_per_frame_each_pass": [1e3 * t for t in per_pass],
            "load_average": os.getloadavg(),
        },
        args.out,
    )


if __name__ == "__main__":
    main()
