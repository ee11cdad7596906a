"""Golden PyTorch values for tests/ops_norm.rs, tests/ops_adam.rs, tests/ops_loss.rs.

Run: /work/torchenv/bin/python tools/golden_dense.py
Each block prints Rust constants; the snippet that produced them is pasted
above the constants in the test file.
"""
import torch

torch.set_printoptions(precision=10)


def arr(name, t):
    v = ", ".join(f"{x:.9e}" for x in t.detach().double().flatten().tolist())
    print(f"const {name}: [f64; {t.numel()}] = [{v}];")


def inputs(n):
    # Exactly representable inputs: k / 8 - 1.5 pattern with a twist.
    return torch.tensor([((i * 7) % 13) / 8.0 - 0.75 for i in range(n)], dtype=torch.float32)


print("// ---- BatchNorm2d")
x = inputs(2 * 3 * 2 * 2).reshape(2, 3, 2, 2)
bn = torch.nn.BatchNorm2d(3)
with torch.no_grad():
    bn.weight.copy_(torch.tensor([1.5, -0.5, 2.0]))
    bn.bias.copy_(torch.tensor([0.25, 0.0, -1.0]))
bn.train()
y = bn(x)
arr("BN2D_X", x)
arr("BN2D_Y_TRAIN", y)
arr("BN2D_RUNNING_MEAN", bn.running_mean)
arr("BN2D_RUNNING_VAR", bn.running_var)
bn.eval()
arr("BN2D_Y_EVAL", bn(x))

print("// ---- BatchNorm1d")
x1 = inputs(4 * 3).reshape(4, 3) * 2.0
bn1 = torch.nn.BatchNorm1d(3)
with torch.no_grad():
    bn1.weight.copy_(torch.tensor([0.5, 1.0, -2.0]))
    bn1.bias.copy_(torch.tensor([0.0, 0.5, 1.0]))
bn1.train()
y1 = bn1(x1)
arr("BN1D_X", x1)
arr("BN1D_Y_TRAIN", y1)
arr("BN1D_RUNNING_MEAN", bn1.running_mean)
arr("BN1D_RUNNING_VAR", bn1.running_var)
bn1.eval()
arr("BN1D_Y_EVAL", bn1(x1))

print("// ---- Adam, 3 steps, fixed gradients")
p = torch.nn.Parameter(torch.tensor([0.5, -1.0, 2.0, 0.0, 3.0]))
g = torch.tensor([0.1, -0.2, 0.3, 0.0, -1.0])
opt = torch.optim.Adam([p], lr=0.01, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)
for step in range(3):
    p.grad = g.clone()
    opt.step()
    arr(f"ADAM_P{step + 1}", p)
p = torch.nn.Parameter(torch.tensor([0.5, -1.0, 2.0, 0.0, 3.0]))
opt = torch.optim.Adam([p], lr=0.01, betas=(0.8, 0.99), eps=1e-6, weight_decay=0.1)
for step in range(3):
    p.grad = g.clone()
    opt.step()
    arr(f"ADAM_WD_P{step + 1}", p)

print("// ---- L1Loss / MSELoss")
pred = torch.tensor([0.5, -1.0, 2.0, 0.25, 3.0, -0.5, 1.0], requires_grad=True)
target = torch.tensor([0.0, -1.0, 1.5, 1.0, -2.0, 0.5, 1.0])
l1 = torch.nn.L1Loss()(pred, target)
l1.backward()
print(f"const L1: f64 = {l1.item():.9e};")
arr("L1_GRAD", pred.grad)
pred.grad = None
l2 = torch.nn.MSELoss()(pred, target)
l2.backward()
print(f"const MSE: f64 = {l2.item():.9e};")
arr("MSE_GRAD", pred.grad)
