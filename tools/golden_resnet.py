#!/usr/bin/env python3
"""Golden values for tests/model_resnet.rs: a torchvision-layout ResNet-18 stem +
layer1 + layer2 at width 8 (same module names as torchvision's resnet18;
BasicBlock copied from torchvision), seeded,
with non-trivial batch-norm statistics, in eval mode.

Writes tests/data/resnet_tiny.safetensors (weights, torchvision names) and
tests/data/resnet_tiny_golden.safetensors (input, target, the three feature maps,
both perceptual losses and the input gradient of the code-variant loss).

Run: /work/torchenv/bin/python tools/golden_resnet.py
"""
import math
import os

import torch
import torch.nn as nn
from safetensors.torch import save_file

from nvs_torch import BasicBlock  # torchvision's BasicBlock (same attribute names)

W = 8
B, H = 2, 32
WEIGHT = 2.0


class TinyResNet(nn.Module):
    """torchvision.models.ResNet's stem, layer1 and layer2, at width W."""

    def __init__(self, w):
        super().__init__()
        self.conv1 = nn.Conv2d(3, w, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(w)
        self.relu = nn.ReLU(inplace=False)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = nn.Sequential(BasicBlock(w, w), BasicBlock(w, w))
        down = nn.Sequential(nn.Conv2d(w, 2 * w, 1, 2, bias=False), nn.BatchNorm2d(2 * w))
        self.layer2 = nn.Sequential(BasicBlock(w, 2 * w, 2, down), BasicBlock(2 * w, 2 * w))

    def forward(self, x):
        r1 = self.relu(self.bn1(self.conv1(x)))
        l1 = self.layer1(self.maxpool(r1))
        l2 = self.layer2(l1)
        return r1, l1, l2


def image(b, c, h, w, phase):
    """The formula reproduced in tests/model_resnet.rs (f64, then f32)."""
    return math.sin(0.37 * b + 1.1 * c + 0.29 * h - 0.17 * w + phase) + 0.3 * math.cos(0.05 * h * w + c + phase)


def make(phase):
    v = [image(b, c, h, w, phase) for b in range(B) for c in range(3) for h in range(H) for w in range(H)]
    return torch.tensor(v, dtype=torch.float64).to(torch.float32).reshape(B, 3, H, H)


def main():
    torch.manual_seed(1234)
    net = TinyResNet(W)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5)
                m.bias.normal_(0.0, 0.2)
                m.running_mean.normal_(0.0, 0.2)
                m.running_var.uniform_(0.5, 2.0)
    net.eval()
    x = make(0.0).requires_grad_(True)
    t = make(0.7)
    r1, l1, l2 = net(x)
    with torch.no_grad():
        tr1, tl1, tl2 = net(t)
    code = WEIGHT * sum(torch.nn.functional.l1_loss(a, b) for a, b in [(r1, tr1), (l1, tl1), (l2, tl2)]) / 3.0
    paper = WEIGHT * torch.nn.functional.mse_loss(l2, tl2)
    (dx,) = torch.autograd.grad(code, x, retain_graph=True)
    (dx_paper,) = torch.autograd.grad(paper, x)
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data")
    sd = {k: v.detach().contiguous() for k, v in net.state_dict().items() if not k.endswith("num_batches_tracked")}
    save_file(sd, os.path.join(here, "resnet_tiny.safetensors"))
    golden = {
        "x": x.detach(), "target": t, "relu1": r1.detach(), "layer1": l1.detach(), "layer2": l2.detach(),
        "loss_code": code.detach().reshape(1), "loss_paper": paper.detach().reshape(1),
        "d_x_code": dx, "d_x_paper": dx_paper,
    }
    save_file({k: v.contiguous() for k, v in golden.items()}, os.path.join(here, "resnet_tiny_golden.safetensors"))
    for k, v in golden.items():
        f = v.flatten()
        print(f"{k}: shape {list(v.shape)} sum {v.sum().item():.6f} first {[round(a, 6) for a in f[:3].tolist()]}")


if __name__ == "__main__":
    main()
