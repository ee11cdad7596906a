#!/usr/bin/env python3
"""Seconds per training step of the NVS network in PyTorch on the CPU: the
column beside ours in `geoaware bench step --torch python3` (src/train/step_bench.rs
runs this script and reads its last stdout line).

A step is what NvsStep runs: zero-grad, forward (train mode: batch
statistics, dropout), pixel loss + optional perceptual loss through a frozen
ResNet-18 or MobileNetV2 trunk (eval mode; --perceptual-net), backward, Adam.
Weights are random (the perceptual network too: the same cost as the real
one). The network is tools/nvs_torch.py's NvsNet.

    python3 tools/bench_nvs_torch.py --model-json '{"size": 64, "feature_scale": 2}' \\
        --batch 16 --pixel l1 --perceptual code --perceptual-weight 2 --lr 1e-3 --steps 5

The last stdout line is JSON: {"seconds_per_step": x, "threads": n}.
"""
import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from nvs_torch import MobileNetV2Features, NvsLoss, NvsNet, ResNetFeatures, full_cfg, make_adam  # noqa: E402


def random_rotations(b, gen):
    """b random rotation matrices [b, 3, 3] (QR of a Gaussian matrix, det +1)."""
    q, r = torch.linalg.qr(torch.randn(b, 3, 3, generator=gen))
    q = q * torch.sign(torch.diagonal(r, dim1=1, dim2=2))[:, None, :]
    det = torch.linalg.det(q)
    q[:, :, 0] *= det[:, None]
    return q


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model-json", default="{}", help="NvsConfig as JSON (missing keys take our defaults)")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--pixel", choices=["l1", "l2"], default="l1")
    ap.add_argument("--perceptual", choices=["code", "paper", "none"], default="code")
    ap.add_argument("--perceptual-weight", type=float, default=2.0)
    ap.add_argument("--perceptual-net", choices=["resnet18", "mobilenet_v2"], default="resnet18")
    ap.add_argument("--mobilenet-taps", default="1,3,6", help="tapped MobileNetV2 blocks, comma-separated")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()

    threads = os.cpu_count() or 1
    torch.set_num_threads(threads)
    torch.manual_seed(a.seed)
    cfg = full_cfg(json.loads(a.model_json))
    net = NvsNet(cfg).train()
    perceptual = None if a.perceptual == "none" or a.perceptual_weight == 0 else a.perceptual
    if not perceptual:
        resnet = None
    elif a.perceptual_net == "mobilenet_v2":
        resnet = MobileNetV2Features(tuple(int(t) for t in a.mobilenet_taps.split(","))).frozen()
    else:
        resnet = ResNetFeatures(64).frozen()
    crit = NvsLoss(a.pixel, perceptual, resnet, a.perceptual_weight)
    opt = make_adam(net.parameters(), a.lr)

    b, s = a.batch, cfg["size"]
    gen = torch.Generator().manual_seed(a.seed)
    images = torch.randn(b, 3, s, s, generator=gen)
    targets = torch.randn(b, 3, s, s, generator=gen)
    backgrounds = torch.randn(b, 3, s, s, generator=gen)
    rotations = random_rotations(b, gen)
    perm = torch.tensor([i ^ 2 if (i ^ 2) < b else i for i in range(b)], dtype=torch.long)

    def step():
        opt.zero_grad(set_to_none=False)
        out, _, _ = net(images, backgrounds, rotations, perm)
        total, _, _ = crit(out, targets)
        total.backward()
        opt.step()
        return total.item()

    for _ in range(2):
        step()
    n = max(a.steps, 1)
    t = time.perf_counter()
    for _ in range(n):
        loss = step()
    sec = (time.perf_counter() - t) / n
    nparams = sum(p.numel() for p in net.parameters())
    print(f"pytorch {torch.__version__} cpu, {threads} threads: batch {b}, {s}x{s}, feature_scale "
          f"{cfg['feature_scale']}, {nparams} parameters, pixel {a.pixel}, perceptual {perceptual or 'off'}"
          f"{' (' + a.perceptual_net + ')' if perceptual else ''}: "
          f"{sec:.4f} s/step (last loss {loss:.4f})")
    print(json.dumps({"seconds_per_step": sec, "threads": threads}))


if __name__ == "__main__":
    main()
