#!/usr/bin/env python3
"""Golden values for tests/model_nvs_golden.rs: 10 training steps of the NVS
network (tools/nvs_torch.py, the twin of src/model/nvs.rs) with the trainer's
loss and Adam, from seeded weights on one fixed batch.

Cases:
- tests/data/nvs_golden.safetensors: configs/tiny.toml's model (size 32,
  feature_scale 16, points 16, appearance 8, background fused, upsampling
  bilinear) with dropout 0 (masks cannot agree), batch 4, pixel L1 +
  perceptual "code" weight 2 on the width-8 ResNet of
  tests/data/resnet_tiny.safetensors, Adam lr 1e-3.
- tests/data/nvs_golden_variant.safetensors: the same sizes with
  no_3d_latent, background "none", upsampling "bilinear_then_transposed",
  pixel L2, no perceptual term.

A trajectory of 10 Adam steps can be ill-conditioned: where a pre-activation
of a ReLU (above all the per-sample units of the Linear heads) passes within
~1e-6 of zero at some step, float32 rounding decides the branch, one gradient
changes by tens of percent, Adam turns that into a parameter change of order
lr, and the later losses move by 1e-5..1e-3 (relative). Such a golden would
test luck, not the code. So each case is run TRIALS more times in float64
from weights perturbed by PERTURB (relative, about float32 rounding) and in
float32; seeds from the given one on are tried until every loss moves by at
most ACCEPT_LOSS and every after-10 tensor by at most ACCEPT_AFTER. The
measured spread is stored (`spread.losses` [10], `spread.after.<name>` [1]).

The reference is computed in float64 from float32 weights and inputs (every
stored value is float32-exact), so it carries (almost) no rounding error of
its own; the script also runs the same steps in float32 and prints how far
PyTorch's own float32 run is from it (the yardstick for the test tolerances).

Stored (all F32): `weights.<name>` (initial parameters and BN buffers, our
names), `input.images` / `input.targets` / `input.backgrounds` [B,3,S,S],
`input.rotations` [B,3,3], `input.perm` [B] (as float), `losses`,
`pixel_losses`, `perceptual_losses` [10] (loss of step k, before its update),
`grad.<name>` (every parameter's gradient at step 1), `forward.output`
(step 1's output), `after.<name>` (a few parameters and buffers after the 10
steps), `buffers1.<name>` (every BN running statistic after step 1).
Metadata: `config` (the NvsConfig as JSON), `pixel`, `perceptual`,
`perceptual_weight`, `lr`, `steps`.

Run: /work/torchenv/bin/python tools/golden_nvs.py (a few minutes on 2 cores: 8 runs per case)
"""
import json
import os
import sys

import numpy as np
import torch
from safetensors.torch import load_file, save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from nvs_torch import NvsLoss, NvsNet, ResNetFeatures, make_adam, state_dict_ours  # noqa: E402

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data")
B = 4
STEPS = 10
LR = 1e-3
PERM = [2, 3, 0, 1]

TINY = {
    "size": 32, "feature_scale": 16, "points": 16, "appearance": 8, "dropout": 0.0,
    "upsampling": "bilinear", "background": "fused", "no_3d_latent": False,
}
VARIANT = dict(TINY, upsampling="bilinear_then_transposed", background="none", no_3d_latent=True)
NOAPP = dict(TINY, appearance=0)

# The conditioning test (see the module docs).
PERTURB = 1e-7
TRIALS = 6
ACCEPT_LOSS = 3e-6
ACCEPT_AFTER = 2e-5
MAX_SEEDS = 30

AFTER = [
    "encoder.1.conv1.weight", "encoder.4.bn2.weight", "geometry.bias", "appearance.weight",
    "decoder_fc.bias", "decoder.2.conv3.weight", "decoder.3.conv3.weight", "fusion.conv2.weight",
    "output.weight", "output.bias",
]
# Running variances only: the running means depend on the biases of the convs
# before batch norm, whose gradient is zero up to rounding noise, so Adam moves
# them by about +-lr per step in a direction set by that noise.
AFTER_BUFFERS = ["encoder.1.bn1.running_var", "decoder.1.bn1.running_var"]


def smooth_images(rng, b, c, s):
    """[b, c, s, s] in about [-1, 1]: per channel a sum of three random
    low-frequency plane waves (float32)."""
    y, x = np.meshgrid(np.arange(s) / s, np.arange(s) / s, indexing="ij")
    out = np.zeros((b, c, s, s))
    for i in range(b):
        for j in range(c):
            for _ in range(3):
                kx, ky = rng.uniform(-3, 3, 2)
                ph, amp = rng.uniform(0, 6.3), rng.uniform(0.2, 0.4)
                out[i, j] += amp * np.sin(6.3 * (kx * x + ky * y) + ph)
    return torch.from_numpy(out.astype(np.float32))


def rotation(axis, angle):
    """Rodrigues: rotation by `angle` about `axis` (float32, row-major)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    r = np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
    return r.astype(np.float32)


def make_net(cfg, seed):
    torch.manual_seed(seed)
    net = NvsNet(cfg)
    with torch.no_grad():
        # Non-trivial affine batch-norm parameters (the running statistics stay
        # 0 / 1: training mode uses batch statistics).
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(0.7, 1.3)
                m.bias.normal_(0.0, 0.1)
    return net


def run(net0, cfg, inputs, loss_cfg, dtype, perturb=None):
    """STEPS Adam steps in `dtype` from a copy of net0; returns the losses,
    step-1 gradients and output, and the final state. `perturb`: a seed; every
    parameter is then multiplied by (1 + PERTURB * N(0, 1)) first."""
    net = NvsNet(cfg)
    net.load_state_dict(net0.state_dict())
    net = net.to(dtype)
    net.train()
    if perturb is not None:
        gen = torch.Generator().manual_seed(perturb)
        with torch.no_grad():
            for p in net.parameters():
                p.mul_(1 + PERTURB * torch.randn(p.shape, generator=gen, dtype=dtype))
    resnet = None
    if loss_cfg["perceptual"] is not None:
        sd = load_file(os.path.join(HERE, "resnet_tiny.safetensors"))
        resnet = ResNetFeatures.from_state_dict(sd).to(dtype)
    crit = NvsLoss(loss_cfg["pixel"], loss_cfg["perceptual"], resnet, loss_cfg["weight"])
    opt = make_adam(net.parameters(), LR)
    x, t, bg, r = (inputs[k].to(dtype) for k in ("images", "targets", "backgrounds", "rotations"))
    perm = inputs["perm"]
    losses, pixels, percs = [], [], []
    grads, out1 = None, None
    for step in range(STEPS):
        opt.zero_grad(set_to_none=False)
        out, _, _ = net(x, bg, r, perm)
        total, pix, per = crit(out, t)
        total.backward()
        if step == 0:
            grads = {n: p.grad.detach().clone() for n, p in net.named_parameters()}
            out1 = out.detach().clone()
            buffers1 = {n: b.detach().clone() for n, b in net.named_buffers() if "running" in n}
        opt.step()
        losses.append(total.item())
        pixels.append(pix.item())
        percs.append(float(per.detach()))
    return {"losses": losses, "pixel": pixels, "perceptual": percs, "grads": grads, "output": out1,
            "buffers1": buffers1, "state": state_dict_ours(net)}


def spread(net0, cfg, inputs, loss_cfg, ref):
    """How far the trajectory moves under float32-sized noise: the float32 run
    and TRIALS float64 runs from weights perturbed by PERTURB (relative).
    Returns per step the max relative loss deviation, and per AFTER tensor the
    max absolute deviation after the last step."""
    runs = [run(net0, cfg, inputs, loss_cfg, torch.float32)]
    runs += [run(net0, cfg, inputs, loss_cfg, torch.float64, perturb=1000 + i) for i in range(TRIALS)]
    loss_dev = [max(abs(r["losses"][k] - ref["losses"][k]) / abs(ref["losses"][k]) for r in runs)
                for k in range(STEPS)]
    after_dev = {k: max((r["state"][k].double() - ref["state"][k].double()).abs().max().item() for r in runs)
                 for k in AFTER + AFTER_BUFFERS if k in ref["state"]}
    return loss_dev, after_dev, runs[0]


def rel(a, b):
    """max|a - b| / max|b|"""
    return ((a.double() - b.double()).abs().max() / b.double().abs().max().clamp_min(1e-30)).item()


def case(path, cfg, loss_cfg, seed):
    """Searches seeds from `seed` on for a well-conditioned trajectory (see
    the module docs), then writes the golden."""
    best = None
    for sd in range(seed, seed + MAX_SEEDS):
        ref, inputs, net0 = make_case(cfg, loss_cfg, sd)
        loss_dev, after_dev, f32 = spread(net0, cfg, inputs, loss_cfg, ref)
        worst_l, worst_a = max(loss_dev), max(after_dev.values())
        ok = worst_l <= ACCEPT_LOSS and worst_a <= ACCEPT_AFTER
        print(f"seed {sd}: noise moves the losses by up to {worst_l:.1e} (rel), the after-{STEPS} tensors by up to "
              f"{worst_a:.1e} (abs){'' if ok else ': rejected'}")
        if best is None or worst_l < best[0]:
            best = (worst_l, sd, ref, inputs, net0, loss_dev, after_dev, f32)
        if ok:
            break
    _, sd, ref, inputs, net0, loss_dev, after_dev, f32 = best
    write(path, cfg, loss_cfg, sd, ref, inputs, net0, loss_dev, after_dev, f32)


def make_case(cfg, loss_cfg, seed):
    net0 = make_net(cfg, seed)
    rng = np.random.default_rng(seed)
    s = cfg["size"]
    rots = [rotation(a, ang) for a, ang in [((0, 1, 0), 0.6), ((1, 0.2, 0), -0.9), ((0.3, 0.4, 1), 2.1),
                                            ((-1, 1, 0.5), 1.3)]]
    inputs = {
        "images": smooth_images(rng, B, 3, s),
        "targets": smooth_images(rng, B, 3, s),
        "backgrounds": smooth_images(rng, B, 3, s),
        "rotations": torch.from_numpy(np.stack(rots)),
        "perm": torch.tensor(PERM, dtype=torch.long),
    }
    ref = run(net0, cfg, inputs, loss_cfg, torch.float64)
    return ref, inputs, net0


def write(path, cfg, loss_cfg, seed, ref, inputs, net0, loss_dev, after_dev, f32):

    out = {f"weights.{k}": v.detach().float().contiguous() for k, v in state_dict_ours(net0).items()}
    for k in ("images", "targets", "backgrounds", "rotations"):
        out[f"input.{k}"] = inputs[k].float().contiguous()
    out["input.perm"] = inputs["perm"].float()
    out["losses"] = torch.tensor(ref["losses"], dtype=torch.float32)
    out["pixel_losses"] = torch.tensor(ref["pixel"], dtype=torch.float32)
    out["perceptual_losses"] = torch.tensor(ref["perceptual"], dtype=torch.float32)
    for k, g in ref["grads"].items():
        out[f"grad.{k}"] = g.float().contiguous()
    out["forward.output"] = ref["output"].float().contiguous()
    for k, v in ref["buffers1"].items():
        out[f"buffers1.{k}"] = v.float().contiguous()
    for k in AFTER + AFTER_BUFFERS:
        if k in ref["state"]:
            out[f"after.{k}"] = ref["state"][k].float().contiguous()
            out[f"spread.after.{k}"] = torch.tensor([after_dev[k]], dtype=torch.float32)
    out["spread.losses"] = torch.tensor(loss_dev, dtype=torch.float32)
    meta = {
        "config": json.dumps(cfg), "pixel": loss_cfg["pixel"], "perceptual": str(loss_cfg["perceptual"]),
        "perceptual_weight": str(loss_cfg["weight"]), "lr": str(LR), "steps": str(STEPS),
        "generator": "tools/golden_nvs.py", "seed": str(seed),
        "spread": f"{TRIALS} float64 runs from weights perturbed by {PERTURB} (relative) and the float32 run",
    }
    save_file(out, path, metadata=meta)

    print(f"== {os.path.basename(path)}: {os.path.getsize(path)} bytes, "
          f"{sum(p.numel() for p in net0.parameters())} parameters")
    print(f"seed {seed}")
    print("losses (f64):", [round(v, 6) for v in ref["losses"]])
    print("noise spread of the losses (rel):", [f"{v:.1e}" for v in loss_dev])
    print("pixel  (f64):", [round(v, 6) for v in ref["pixel"]])
    lr = [abs(a - b) / abs(b) for a, b in zip(f32["losses"], ref["losses"])]
    print(f"torch f32 vs f64: losses max rel {max(lr):.2e} (step 1 {lr[0]:.2e})")
    # The biases of convs followed by batch norm (training mode) have a zero
    # gradient analytically; f64 gives ~1e-17, f32 rounding noise.
    zero = {k for k, g in ref["grads"].items() if g.abs().max() < 1e-12}
    worst = max((rel(f32["grads"][k], g), k) for k, g in ref["grads"].items() if k not in zero)
    print(f"torch f32 vs f64: step-1 grads max (max-abs-scaled) rel {worst[0]:.2e} ({worst[1]})")
    worst = max((f32["grads"][k].abs().max().item() / ref["grads"][k.replace(".bias", ".weight")].abs().max().item(), k)
                for k in zero)
    print(f"torch f32: {len(zero)} zero-gradient biases (before BN): max |g| / max |g of the weight| "
          f"{worst[0]:.2e} ({worst[1]})")
    print(f"torch f32 vs f64: step-1 output rel {rel(f32['output'], ref['output']):.2e}")
    worst = max((rel(f32["buffers1"][k], v), k) for k, v in ref["buffers1"].items())
    print(f"torch f32 vs f64: step-1 BN running stats max rel {worst[0]:.2e} ({worst[1]})")
    worst = max(((f32["state"][k].double() - ref["state"][k].double()).abs().max().item(), k)
                for k in AFTER + AFTER_BUFFERS if k in ref["state"])
    print(f"torch f32 vs f64: after-10 params / running vars max abs diff {worst[0]:.2e} ({worst[1]})")


def main():
    """All cases, or those named on the command line (main, variant, noapp)."""
    import sys
    want = set(sys.argv[1:]) or {"main", "variant", "noapp"}
    if "main" in want:
        case(os.path.join(HERE, "nvs_golden.safetensors"), TINY,
             {"pixel": "l1", "perceptual": "code", "weight": 2.0}, seed=4327)
    if "variant" in want:
        case(os.path.join(HERE, "nvs_golden_variant.safetensors"), VARIANT,
             {"pixel": "l2", "perceptual": None, "weight": 0.0}, seed=8775)
    if "noapp" in want:
        # The "no appearance" ablation (model.appearance = 0).
        case(os.path.join(HERE, "nvs_golden_noapp.safetensors"), NOAPP,
             {"pixel": "l1", "perceptual": None, "weight": 0.0}, seed=100)


if __name__ == "__main__":
    main()
