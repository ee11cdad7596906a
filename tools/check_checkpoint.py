#!/usr/bin/env python3
"""Loads a geoaware checkpoint with the `safetensors` package and PyTorch and
prints its metadata and every tensor's name, dtype and shape.

    python tools/check_checkpoint.py RUN/checkpoints/step_000100.safetensors
    python tools/check_checkpoint.py CKPT --autoencoder 8   # also load_state_dict into
                                                            # the engine's test autoencoder

It shows how a PyTorch user loads one: the model tensors (every name not under
`optimizer.`) form a `state_dict` with PyTorch's names and layouts; batch
norm's `num_batches_tracked` is not stored (PyTorch fills it in), so
`model.load_state_dict(model_sd)` works with `strict=True`.
Needs: torch, safetensors (not used by CI).
"""
import argparse
import sys

import torch
from safetensors import safe_open
from safetensors.torch import load_file


def autoencoder(w):
    """The network of src/nn/autoencoder.rs with the same parameter names."""
    nn = torch.nn

    class AE(nn.Module):
        def __init__(self):
            super().__init__()
            self.enc1 = nn.Conv2d(3, w, 3, padding=1)
            self.enc1_bn = nn.BatchNorm2d(w)
            self.enc2 = nn.Conv2d(w, 2 * w, 3, padding=1)
            self.enc2_bn = nn.BatchNorm2d(2 * w)
            self.dec1 = nn.Conv2d(2 * w, w, 3, padding=1)
            self.dec1_bn = nn.BatchNorm2d(w)
            self.up2 = nn.ConvTranspose2d(w, w, 2, stride=2)
            self.out = nn.Conv2d(w, 3, 1)

        def forward(self, x):
            f = torch.nn.functional
            x = f.max_pool2d(f.relu(self.enc1_bn(self.enc1(x))), 2)
            x = f.max_pool2d(f.relu(self.enc2_bn(self.enc2(x))), 2)
            x = f.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            x = f.relu(self.dec1_bn(self.dec1(x)))
            return self.out(f.relu(self.up2(x)))

    return AE()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--autoencoder", type=int, metavar="WIDTH", help="load into the test autoencoder of this width")
    a = ap.parse_args()

    with safe_open(a.checkpoint, framework="pt") as f:
        meta = f.metadata() or {}
    sd = load_file(a.checkpoint)
    print(f"{a.checkpoint}: {len(sd)} tensors")
    for k in sorted(meta):
        v = meta[k]
        print(f"  meta {k} = {v if len(v) <= 80 else v[:77] + '...'}")
    if meta.get("format") != "geoaware-checkpoint":
        print("  (no format=geoaware-checkpoint: not written by save_checkpoint)")
    model = {k: v for k, v in sd.items() if not k.startswith("optimizer.")}
    opt = {k: v for k, v in sd.items() if k.startswith("optimizer.")}
    for k, v in model.items():
        print(f"  {k:40s} {str(v.dtype):14s} {list(v.shape)}")
    n_avg = sum(k.startswith("optimizer.exp_avg.") for k in opt)
    n_sq = sum(k.startswith("optimizer.exp_avg_sq.") for k in opt)
    print(f"  + optimizer: {n_avg} exp_avg, {n_sq} exp_avg_sq tensors")
    for k, v in opt.items():
        base = k.split(".", 2)[2]
        if base not in model or model[base].shape != v.shape:
            sys.exit(f"error: {k} {list(v.shape)} has no model tensor {base} of that shape")
    n = sum(v.numel() for k, v in model.items() if "running_" not in k)
    print(f"  parameters: {n} scalars")
    bad = [k for k, v in sd.items() if not torch.isfinite(v).all()]
    if bad:
        sys.exit(f"error: non-finite values in {bad}")

    if a.autoencoder:
        net = autoencoder(a.autoencoder)
        r = net.load_state_dict(model, strict=True)
        print(f"  load_state_dict(strict=True) into the width-{a.autoencoder} autoencoder: {r}")
        net.eval()
        with torch.no_grad():
            y = net(torch.zeros(1, 3, 16, 16))
        print(f"  eval forward on zeros [1,3,16,16] -> {list(y.shape)}, mean {y.mean().item():.6f}")


if __name__ == "__main__":
    main()
