"""Golden values for tests/ops_conv.rs (run: /work/torchenv/bin/python tools/golden_conv.py).

Inputs are exactly representable: x_i = ((7 i) % 11 - 5) / 8, w_i = ((5 i) % 9 - 4) / 4,
b_i = (i - 1) / 2, flattened in PyTorch's (row-major) order.
"""
import torch

torch.set_printoptions(precision=8)


def xs(shape):
    n = 1
    for d in shape:
        n *= d
    return torch.tensor([((7 * i) % 11 - 5) / 8 for i in range(n)], dtype=torch.float64).reshape(shape)


def ws(shape):
    n = 1
    for d in shape:
        n *= d
    return torch.tensor([((5 * i) % 9 - 4) / 4 for i in range(n)], dtype=torch.float64).reshape(shape)


def bs(n):
    return torch.tensor([(i - 1) / 2 for i in range(n)], dtype=torch.float64)


def show(name, t):
    print(f"// {name} shape {list(t.shape)}")
    print(f"const {name}: [f64; {t.numel()}] = [" + ", ".join(repr(float(v)) for v in t.detach().flatten()) + "];")


# 1. ConvTranspose2d k=3 s=2 p=1 output_padding=1, Cin=2 Cout=1, input 2x2 -> 4x4, bias.
m = torch.nn.ConvTranspose2d(2, 1, 3, stride=2, padding=1, output_padding=1).double()
with torch.no_grad():
    m.weight.copy_(ws([2, 1, 3, 3]))
    m.bias.copy_(bs(1))
show("GOLD_CT3", m(xs([1, 2, 2, 2])))

# 2. ConvTranspose2d k=2 s=2 p=0, Cin=2 Cout=2, input 2x3 -> 4x6, no bias.
m = torch.nn.ConvTranspose2d(2, 2, 2, stride=2, padding=0, bias=False).double()
with torch.no_grad():
    m.weight.copy_(ws([2, 2, 2, 2]))
show("GOLD_CT2", m(xs([1, 2, 2, 3])))

# 3. Conv2d k=3 s=2 p=1, C=2 O=2, input 5x6 -> 3x3, bias.
m = torch.nn.Conv2d(2, 2, 3, stride=2, padding=1).double()
with torch.no_grad():
    m.weight.copy_(ws([2, 2, 3, 3]))
    m.bias.copy_(bs(2))
show("GOLD_C3S2", m(xs([1, 2, 5, 6])))
