#!/usr/bin/env python3
"""Convert torchvision's ResNet-18 state dict (.pth) into a safetensors file with
the same parameter names, for geoaware's perceptual loss (`ResNet18::load`).

  python tools/convert_torchvision.py resnet18-f37072fd.pth resnet18.safetensors

Tensors are written as contiguous float32 under torchvision's names
(`conv1.weight`, `bn1.running_var`, `layer1.0.conv1.weight`, ...); the integer
`*.num_batches_tracked` counters are dropped. layer3, layer4 and fc are kept
(geoaware reports them as unused). A checkpoint wrapped as {"state_dict": ...} or
saved as a whole module is unwrapped; a "module." prefix (DataParallel) is removed.

  python tools/convert_torchvision.py --self-test
builds a randomly initialised ResNet-18 with torchvision's module names (the
torchvision package is not needed), saves it as .pth, converts it and checks the
round trip.
"""
import argparse
import os
import sys
import tempfile

import torch
from safetensors.torch import load_file, save_file

REQUIRED = ["conv1.weight", "bn1.weight", "bn1.bias", "bn1.running_mean", "bn1.running_var",
            "layer1.0.conv1.weight", "layer2.0.downsample.0.weight", "layer2.1.bn2.running_var"]


def state_dict_of(obj):
    if isinstance(obj, torch.nn.Module):
        obj = obj.state_dict()
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise SystemExit(f"error: expected a state dict, got {type(obj).__name__}")
    return obj


def convert(src, dst):
    try:
        obj = torch.load(src, map_location="cpu", weights_only=True)
    except Exception:  # whole pickled modules need the full unpickler
        obj = torch.load(src, map_location="cpu", weights_only=False)
    sd = state_dict_of(obj)
    out = {}
    for k, v in sd.items():
        if not torch.is_tensor(v) or k.endswith("num_batches_tracked"):
            continue
        k = k[len("module."):] if k.startswith("module.") else k
        out[k] = v.detach().to(torch.float32).contiguous()
    missing = [k for k in REQUIRED if k not in out]
    if missing:
        raise SystemExit(f"error: {src} is not a torchvision ResNet state dict: it lacks {', '.join(missing)}")
    if out["conv1.weight"].shape != (64, 3, 7, 7):
        print(f"note: conv1.weight is {list(out['conv1.weight'].shape)} (torchvision's resnet18 has [64, 3, 7, 7])")
    tmp = dst + ".tmp"
    save_file(out, tmp, metadata={"source": os.path.basename(src), "format": "torchvision resnet state dict"})
    os.replace(tmp, dst)
    print(f"wrote {dst}: {len(out)} tensors, {sum(v.numel() for v in out.values())} values")
    return out


def torchvision_resnet18():
    """torchvision.models.resnet18() module structure (names and shapes)."""
    import torch.nn as nn

    class BasicBlock(nn.Module):
        def __init__(self, cin, cout, stride=1, down=None):
            super().__init__()
            self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
            self.bn1 = nn.BatchNorm2d(cout)
            self.relu = nn.ReLU(inplace=True)
            self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
            self.bn2 = nn.BatchNorm2d(cout)
            self.downsample = down

    def layer(cin, cout, stride):
        down = None
        if stride != 1 or cin != cout:
            down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
        return nn.Sequential(BasicBlock(cin, cout, stride, down), BasicBlock(cout, cout))

    m = nn.Module()
    m.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
    m.bn1 = nn.BatchNorm2d(64)
    m.layer1 = layer(64, 64, 1)
    m.layer2 = layer(64, 128, 2)
    m.layer3 = layer(128, 256, 2)
    m.layer4 = layer(256, 512, 2)
    m.fc = nn.Linear(512, 1000)
    return m


def self_test():
    torch.manual_seed(0)
    m = torchvision_resnet18()
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.normal_()
                mod.running_var.uniform_(0.5, 2.0)
    sd = m.state_dict()
    assert sum(v.numel() for k, v in sd.items() if "running" not in k and "num_batches" not in k) == 11689512
    with tempfile.TemporaryDirectory() as d:
        pth, st = os.path.join(d, "resnet18.pth"), os.path.join(d, "resnet18.safetensors")
        torch.save(sd, pth)
        convert(pth, st)
        back = load_file(st)
        want = {k: v for k, v in sd.items() if not k.endswith("num_batches_tracked")}
        assert set(back) == set(want), set(back) ^ set(want)
        for k, v in want.items():
            assert back[k].dtype == torch.float32 and torch.equal(back[k], v.float()), k
    print("self-test ok: 11,689,512 parameters, names and values round-trip")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", nargs="?", help="torchvision resnet18 .pth (state dict)")
    ap.add_argument("dst", nargs="?", help="output .safetensors")
    ap.add_argument("--self-test", action="store_true")
    a = ap.parse_args()
    if a.self_test:
        return self_test()
    if not a.src or not a.dst:
        ap.error("give SRC.pth and DST.safetensors (or --self-test)")
    if not os.path.exists(a.src):
        sys.exit(f"error: {a.src} does not exist")
    convert(a.src, a.dst)


if __name__ == "__main__":
    main()
