#!/usr/bin/env python3
"""Times the same kernels as `geoaware bench kernels` in PyTorch on the CPU.

`geoaware bench kernels --torch python3` runs this script itself: it writes one
case per line on stdin (`key<TAB>op<TAB>d0,d1,...`) and reads `key<TAB>ms`
lines back, so both columns come from one command. PyTorch is optional: the
bench runs without it. Run by hand with the same input format:

    printf 'c\tconv2d_fwd\t16,32,32,128,128,3,1,1\n' | python3 tools/bench_torch.py
"""
import argparse
import sys
import time

import torch
import torch.nn.functional as F


def median_ms(fn, reps):
    fn()  # warm-up
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2]


def make(op, d):
    r = torch.randn
    if op.startswith("conv2d"):
        n, ci, co, h, w, k, s, p = d
        x, wt, b = r(n, ci, h, w), r(co, ci, k, k), r(co)
        y = F.conv2d(x, wt, b, s, p)
        if op == "conv2d_fwd":
            return lambda: F.conv2d(x, wt, b, s, p)
        if op == "conv2d_bwd_input":
            return lambda: torch.nn.grad.conv2d_input(x.shape, wt, y, s, p)
        return lambda: (torch.nn.grad.conv2d_weight(x, wt.shape, y, s, p), y.sum((0, 2, 3)))
    if op.startswith("convT"):
        n, ci, co, h, w, k, s = d
        x, wt, b = r(n, ci, h, w), r(ci, co, k, k), r(co)
        y = F.conv_transpose2d(x, wt, b, s)
        if op == "convT_fwd":
            return lambda: F.conv_transpose2d(x, wt, b, s)
        if op == "convT_bwd_input":
            return lambda: F.conv2d(y, wt, None, s)
        xr = x.detach().requires_grad_(False)
        wr = wt.detach().requires_grad_(True)

        def bwd_w():
            wr.grad = None
            F.conv_transpose2d(xr, wr, None, s).backward(y)
        return bwd_w
    if op.startswith("linear"):
        m, k, n = d
        x, w, b = r(m, k), r(n, k), r(n)
        dy = r(m, n)
        if op == "linear_fwd":
            return lambda: torch.addmm(b, x, w.t())
        if op == "linear_bwd_input":
            return lambda: dy @ w
        return lambda: (dy.t() @ x, dy.sum(0))
    if op.startswith("dw_"):
        # PyTorch's depthwise conv (groups = channels) in its own NCHW layout.
        n, c, h, w, s = d
        x, wt, b = r(n, c, h, w), r(c, 1, 3, 3), r(c)
        y = F.conv2d(x, wt, b, s, 1, 1, c)
        if op == "dw_nhwc_fwd":
            return lambda: F.relu6(F.conv2d(x, wt, b, s, 1, 1, c))
        if op == "dw_nhwc_bwd_input":
            return lambda: torch.nn.grad.conv2d_input(x.shape, wt, y, s, 1, 1, c)
        return lambda: (torch.nn.grad.conv2d_weight(x, wt.shape, y, s, 1, 1, c), y.sum((0, 2, 3)))
    if op.startswith("maxpool"):
        n, c, h, w = d
        x = r(n, c, h, w, requires_grad=True)
        if op == "maxpool_fwd":
            return lambda: F.max_pool2d(x.detach(), 2, 2, return_indices=True)
        y, idx = F.max_pool2d(x.detach(), 2, 2, return_indices=True)
        return lambda: F.max_unpool2d(y, idx, 2, 2, output_size=(h, w))
    if op.startswith("upsample"):
        n, c, h, w = d
        x = r(n, c, h, w)
        if op == "upsample_fwd":
            return lambda: F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
        xr = x.clone().requires_grad_(True)
        g = r(n, c, 2 * h, 2 * w)

        def bwd():
            xr.grad = None
            F.interpolate(xr, scale_factor=2, mode="bilinear", align_corners=True).backward(g)
        return bwd
    if op.startswith("bn"):
        n, c, h, w = d
        bn = torch.nn.BatchNorm2d(c).train()
        x = r(n, c, h, w)
        if op == "bn_fwd":
            return lambda: bn(x)
        xr = x.clone().requires_grad_(True)
        g = r(n, c, h, w)

        def bwd():
            xr.grad = None
            bn(xr).backward(g)
        return bwd
    if op == "relu_fwd":
        x = r(d[0])
        return lambda: torch.relu(x)
    if op == "relu_bwd":
        x, g = r(d[0]), r(d[0])
        return lambda: torch.where(x > 0, g, torch.zeros(()))
    if op == "l1_loss":
        p, t = r(d[0]), r(d[0])
        return lambda: ((p - t).abs().mean(), torch.sign(p - t) / d[0])
    if op == "dropout_fwd":
        x = r(d[0])
        return lambda: F.dropout(x, 0.3, True)
    if op == "concat":
        n, c1, c2, h, w = d
        a, b = r(n, c1, h, w), r(n, c2, h, w)
        return lambda: torch.cat([a, b], 1)
    if op == "rotate_fwd":
        b, n = d
        p, rot = r(b, n, 3), r(b, 3, 3)
        return lambda: torch.bmm(p, rot.transpose(1, 2))
    if op == "warp":
        b, c, h, w, oh, ow = d
        src = r(b, c, h, w)
        theta = torch.tensor([[0.9, 0.05, 0.1], [-0.05, 0.9, 0.1]]).expand(b, 2, 3)
        grid = F.affine_grid(theta, (b, c, oh, ow), align_corners=True)
        return lambda: F.grid_sample(src, grid, mode="bilinear", align_corners=True)
    if op == "adam":
        p = torch.nn.Parameter(r(d[0]))
        p.grad = r(d[0])
        opt = torch.optim.Adam([p], lr=1e-3, foreach=False)
        return lambda: opt.step()
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    torch.manual_seed(0)
    with torch.no_grad():
        pass
    for line in sys.stdin:
        line = line.rstrip("\n")
        if not line:
            continue
        key, op, dims = line.split("\t")
        d = [int(v) for v in dims.split(",")]
        fn = make(op, d)
        if fn is None:
            continue
        print(f"{key}\t{median_ms(fn, args.reps):.4f}", flush=True)


if __name__ == "__main__":
    main()
