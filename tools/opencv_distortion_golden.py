#!/usr/bin/env python3
"""Writes tests/data/opencv_distortion_grid.json: OpenCV's lens model on a
synthetic grid (cv2.projectPoints with K = I, no rotation or translation),
for tests/import_rig.rs. Needs opencv-python-headless and numpy (not CI).

    pip install opencv-python-headless numpy && python3 tools/opencv_distortion_golden.py
"""
import json
import os

import cv2
import numpy as np

xs = np.linspace(-0.6, 0.6, 9)
grid = np.array([[x, y, 1.0] for y in xs for x in xs])
cases = []
for dist in ([-0.21, 0.07, 0.0013, -0.0021, -0.011], [0.3, -0.1, 0.002, 0.001, 0.02, 0.25, -0.05, 0.01], [-0.35, 0.15, 0.0, 0.0]):
    out, _ = cv2.projectPoints(grid, np.zeros(3), np.zeros(3), np.eye(3), np.array(dist))
    cases.append({"dist": dist, "distorted": out.reshape(-1, 2).tolist()})
doc = {"source": f"cv2.projectPoints, OpenCV {cv2.__version__}", "points": grid[:, :2].tolist(), "cases": cases}
path = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "opencv_distortion_grid.json")
with open(path, "w") as f:
    json.dump(doc, f)
print(path)
