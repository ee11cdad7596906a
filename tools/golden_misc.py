"""Golden PyTorch values for tests/ops_upsample.rs, tests/ops_pool.rs and
tests/ops_elementwise.rs (dropout scaling). Run with /work/torchenv/bin/python;
paste the printed arrays into the tests. CI never runs this."""
import torch
import torch.nn.functional as F

torch.set_printoptions(precision=9)


def arr(name, t):
    v = t.detach().reshape(-1).double().tolist()
    print(f"const {name}: [f64; {len(v)}] = [" + ", ".join(repr(float(x)) for x in v) + "];")


# Upsample: a tiny odd-size input [1, 2, 3, 5], scale 2.
x = (torch.arange(30, dtype=torch.float64).reshape(1, 2, 3, 5) * 0.37 % 1.9 - 0.8).float()
g = (torch.arange(1 * 2 * 6 * 10, dtype=torch.float64).reshape(1, 2, 6, 10) * 0.61 % 1.3 - 0.6).float()
arr("UP_X", x)
arr("UP_G", g)
for ac in (True, False):
    xr = x.clone().requires_grad_(True)
    y = F.interpolate(xr, scale_factor=2, mode="bilinear", align_corners=ac)
    (y * g).sum().backward()
    tag = "AC" if ac else "NOAC"
    arr(f"UP_Y_{tag}", y)
    arr(f"UP_DX_{tag}", xr.grad)

# Max pool 3x3 / 2 / 1 on [1, 2, 5, 6] with ties (values quantised to a few levels).
xp = torch.tensor([[3, 1, 3, 0, 2, 2], [1, 3, 0, 3, 2, 1], [0, 0, 1, 1, 1, 0], [2, 2, 0, 2, 3, 3], [1, 2, 2, 0, 3, 1]]
                  + [[-1, -1, -2, -1, -1, -3], [-1, -2, -1, -1, -3, -1], [0, -1, 0, -2, -2, -2], [-3, -1, -1, -1, -2, -1], [-1, -1, -2, 0, -1, -1]],
                  dtype=torch.float32).reshape(1, 2, 5, 6)
gp = (torch.arange(1 * 2 * 3 * 3, dtype=torch.float64).reshape(1, 2, 3, 3) * 0.43 % 1.1 - 0.5).float()
arr("MP_X", xp)
arr("MP_G", gp)
xr = xp.clone().requires_grad_(True)
y, idx = F.max_pool2d(xr, 3, 2, 1, return_indices=True)
(y * gp).sum().backward()
arr("MP_Y", y)
print("const MP_IDX: [u32; %d] = [%s];" % (idx.numel(), ", ".join(str(int(i)) for i in idx.reshape(-1))))
arr("MP_DX", xr.grad)

# Dropout scaling: kept elements are x / (1 - p); eval is identity.
torch.manual_seed(0)
xd = torch.linspace(-2, 2, 16)
d = torch.nn.Dropout(0.3)
d.train()
yd = d(xd)
kept = yd != 0
print("dropout train: kept y / x =", (yd[kept] / xd[kept]).unique().tolist(), "expected", 1 / 0.7)
d.eval()
print("dropout eval identity:", bool(torch.equal(d(xd), xd)))
