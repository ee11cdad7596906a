#!/usr/bin/env python3
"""Writes the Human3.6M-layout pose fixture of tests/import_h36m.rs with cdflib
(an independent CDF writer, so the importer's CDF reader is checked against
it): S1 "Walking 1" and S9 "Walking", D3_Positions as Human3.6M stores them
(one zVariable "Pose", one record of [frames, 96] float32: 32 joints x xyz,
world mm, z up), and the same poses as .npy for the test to compare with.

    pip install cdflib numpy && python3 tools/h36m_cdf_fixture.py
"""
import os

import cdflib
import numpy as np
from cdflib.cdfwrite import CDF as CDFWriter

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "h36m")
# The 17 joints of the dataset format in Human3.6M's 32-joint order.
SUBSET = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
REST = np.array([
    [0, 0, 950], [-120, 0, 930], [-130, 20, 520], [-130, 0, 90], [120, 0, 930], [130, 20, 520], [130, 0, 90],
    [0, 10, 1180], [0, 0, 1420], [0, -40, 1540], [0, -10, 1680], [190, 0, 1400], [220, 0, 1130], [230, -20, 880],
    [-190, 0, 1400], [-220, 0, 1130], [-230, -20, 880]], dtype=np.float64)


def poses(frames, seed):
    rng = np.random.default_rng(seed)
    out = np.zeros((frames, 32, 3))
    for f in range(frames):
        a = 0.15 * f + seed
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        p = REST @ rot.T + np.array([150 * np.sin(0.2 * f), 100 * np.cos(0.3 * f), 0])
        p[[12, 13, 15, 16], 1] += 120 * np.sin(0.5 * f) * np.array([1, 1, -1, -1])
        full = np.repeat(p[:1], 32, axis=0) + rng.normal(0, 5, (32, 3))
        full[SUBSET] = p
        out[f] = full
    return out.astype(np.float32)


# S1 uncompressed, S9 gzip-compressed (cdflib's default): the reader must take both.
for subject, action, frames, seed, compress in [("S1", "Walking 1", 10, 1, 0), ("S9", "Walking", 8, 2, 6)]:
    d = os.path.join(OUT, subject, "MyPoseFeatures", "D3_Positions")
    os.makedirs(d, exist_ok=True)
    path = os.path.join(d, action + ".cdf")
    if os.path.exists(path):
        os.remove(path)
    p = poses(frames, seed)
    w = CDFWriter(path, cdf_spec={"Majority": "row_major", "Encoding": 6})
    spec = {"Variable": "Pose", "Data_Type": 21, "Num_Elements": 1, "Rec_Vary": True, "Dim_Sizes": [frames, 96], "Compress": compress}
    w.write_var(spec, var_attrs={}, var_data=p.reshape(1, frames, 96))
    w.close()
    back = cdflib.CDF(path).varget("Pose")
    assert back.shape == (1, frames, 96) and np.array_equal(back.reshape(frames, 32, 3), p)
    np.save(os.path.join(OUT, f"{subject}_{action.replace(' ', '_')}_17.npy"), p[:, SUBSET])
    print(path, back.shape, back.dtype, cdflib.CDF(path).varinq("Pose").Compress)
