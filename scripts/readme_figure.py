"""Draw the true boxes of one drone frame of a synthetic capture (the README picture).

    .venv/bin/python scripts/readme_figure.py CAPTURE_DIR --frame 400 --out docs/demo_frame.png

The truth corners are in plate pixels; they are mapped into the (hovering) drone
frame through the inverse of the frame's true frame->plate homography.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import av
import cv2
import numpy as np
import pyarrow.parquet as pq

from truebox.generator.geometry import apply_homography


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("capture", type=Path)
    ap.add_argument("--frame", type=int, default=400)
    ap.add_argument("--out", type=Path, default=Path("docs/demo_frame.png"))
    ap.add_argument("--width", type=int, default=960, help="width of the written picture")
    args = ap.parse_args()

    frames = pq.read_table(args.capture / "truth_frames.parquet").to_pydict()
    row = frames["frame"].index(args.frame)
    H_frame_from_plate = np.linalg.inv(np.asarray(frames["H_plate_from_frame"][row]).reshape(3, 3))
    with av.open(str(args.capture / "drone.mp4")) as container:
        for i, f in enumerate(container.decode(video=0)):
            if i == row:
                image = f.to_ndarray(format="bgr24")
                break
    truth = pq.read_table(args.capture / "truth.parquet").to_pydict()
    for k in range(len(truth["frame"])):
        if truth["frame"][k] != args.frame:
            continue
        corners = apply_homography(H_frame_from_plate, np.asarray(truth["corners_px"][k]).reshape(4, 2))
        pts = np.round(corners * 4).astype(np.int32)  # 2 fractional bits: sub-pixel drawing
        cv2.polylines(image, [pts], True, (0, 220, 255), 2, cv2.LINE_AA, shift=2)
        cv2.line(image, tuple(pts[0]), tuple(pts[1]), (0, 0, 255), 3, cv2.LINE_AA, shift=2)  # front edge
        c = corners.mean(axis=0)
        label = f"{truth['class'][k]} {truth['track_id'][k]}  {truth['speed_mps'][k]:.1f} m/s"
        cv2.putText(image, label, (int(c[0]) + 12, int(c[1]) - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, label, (int(c[0]) + 12, int(c[1]) - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    scale = args.width / image.shape[1]
    image = cv2.resize(image, (args.width, round(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), image)
    print(args.out)


if __name__ == "__main__":
    main()
