#!/usr/bin/env python3
"""PyTorch twin of src/model/nvs.rs (the NVS network of SPEC section 1) and of
the trainer's loss (pixel L1 / L2 + optional perceptual ResNet-18 term).

The module and state_dict names are exactly our parameter names
(`encoder.1.conv1.weight`, `encoder.1.bn1.running_mean`, `geometry.weight`,
`appearance.weight`, `decoder_fc.weight`, `decoder.2.up.weight` (transposed
up-sampling only), `decoder.1.conv3.bias`, `background.bn2.weight`,
`fusion.conv1.weight`, `output.weight`, ...), less
PyTorch's `*.num_batches_tracked` (use `state_dict_ours`). Our row-split Linear
layers (`NAME.weight.part{k}`, used only where a weight exceeds the storage
binding limit) map to these plain names with `split_state_dict` /
`merge_state_dict`.

    net = NvsNet({"size": 32, "feature_scale": 16, "points": 16, "appearance": 8,
                  "dropout": 0.0, "upsampling": "bilinear", "background": "fused",
                  "no_3d_latent": False})
    output, points, appearance = net(images, backgrounds, rotations, perm)

- images, backgrounds: [B, 3, S, S] (normalised image space); backgrounds are
  ignored with background "none" (pass None or anything).
- rotations: [B, 3, 3], the rotation R of each sample (points P' = P R^T).
- perm: [B] long, sample i takes the appearance vector of sample perm[i].
- output [B, 3, S, S], points [B, N, 3] (unrotated), appearance [B, A]
  (before the swap), as NvsOutputs in src/model/nvs.rs.

`NvsLoss` is the trainer's loss: pixel mean |d| (or mean d^2) + perceptual
("code": weight / 3 * sum of the mean L1 differences of relu1, layer1, layer2;
"paper": weight * mean squared difference of layer2) of a frozen
torchvision-layout ResNet-18 in eval mode. `make_adam` is torch.optim.Adam
with our defaults (src/ops/adam.rs: betas (0.9, 0.999), eps 1e-8).
"""
import torch
import torch.nn as nn
import torch.nn.functional as F

# src/ops/adam.rs AdamCfg::default()
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
# src/ops/norm.rs BnCfg::default() (PyTorch's defaults too)
BN_EPS = 1e-5
BN_MOMENTUM = 0.1

DEFAULT_CFG = {
    "size": 64,
    "feature_scale": 2,
    "points": 200,
    "appearance": 128,
    "dropout": 0.3,
    "upsampling": "bilinear",
    "background": "fused",
    "no_3d_latent": False,
}


def full_cfg(cfg):
    """Our NvsConfig with serde defaults filled in; unknown keys are errors
    (deny_unknown_fields)."""
    unknown = set(cfg) - set(DEFAULT_CFG)
    if unknown:
        raise ValueError(f"model config: unknown field(s) {sorted(unknown)}")
    c = dict(DEFAULT_CFG)
    c.update(cfg)
    if c["upsampling"] not in ("bilinear", "bilinear_then_transposed"):
        raise ValueError(f"model config: field 'upsampling': {c['upsampling']!r}")
    if c["background"] not in ("fused", "none"):
        raise ValueError(f"model config: field 'background': {c['background']!r}")
    if c["size"] < 8 or c["size"] % 8 != 0:
        raise ValueError(f"model config: field 'size': {c['size']} is not a positive multiple of 8")
    if c["feature_scale"] <= 0 or 64 % c["feature_scale"] != 0:
        raise ValueError(f"model config: field 'feature_scale': {c['feature_scale']} does not divide 64")
    w3 = 512 // c["feature_scale"]
    if not 0 <= c["appearance"] < w3:
        raise ValueError(f"model config: field 'appearance': {c['appearance']} must be in 0..{w3}")
    return c


def widths(cfg):
    f = cfg["feature_scale"]
    return [64 // f, 128 // f, 256 // f, 512 // f]


def conv3(cin, cout):
    return nn.Conv2d(cin, cout, 3, 1, 1, bias=True)


def bn(c):
    return nn.BatchNorm2d(c, eps=BN_EPS, momentum=BN_MOMENTUM)


class EncoderStage(nn.Module):
    """2 x (conv3x3 pad 1 -> BN -> ReLU), then a 2x2 max-pool (stages 1-3)."""

    def __init__(self, cin, cout, pool):
        super().__init__()
        self.conv1, self.bn1 = conv3(cin, cout), bn(cout)
        self.conv2, self.bn2 = conv3(cout, cout), bn(cout)
        self.pool = pool

    def forward(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        return F.max_pool2d(x, 2, 2) if self.pool else x


class UpBlock(nn.Module):
    """Upsample x2 (bilinear align_corners=True, or ConvTranspose2d 2x2
    stride 2 keeping the channels, named `up`), conv3x3-BN-ReLU, 2 x
    (conv3x3-ReLU); `short`: without the 2 x (conv3x3-ReLU) (the last block
    with background "fused", where they follow the background's
    concatenation, as the authors' `unetUp`)."""

    def __init__(self, cin, cout, transposed, short=False):
        super().__init__()
        self.transposed = transposed
        self.short = short
        if transposed:
            self.up = nn.ConvTranspose2d(cin, cin, 2, 2, 0, bias=True)
        self.conv1, self.bn1 = conv3(cin, cout), bn(cout)
        if not short:
            self.conv2 = conv3(cout, cout)
            self.conv3 = conv3(cout, cout)

    def forward(self, x):
        if self.transposed:
            x = self.up(x)
        else:
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
        x = F.relu(self.bn1(self.conv1(x)))
        if self.short:
            return x
        x = F.relu(self.conv2(x))
        return F.relu(self.conv3(x))


class BackgroundBlock(nn.Module):
    """2 x (conv3x3-BN-ReLU), 3 -> w0 (names background.conv{1,2}, background.bn{1,2})."""

    def __init__(self, w0):
        super().__init__()
        self.conv1, self.bn1 = conv3(3, w0), bn(w0)
        self.conv2, self.bn2 = conv3(w0, w0), bn(w0)

    def forward(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(x)))


class FusionBlock(nn.Module):
    """After the concatenation [decoder, background]: 2 x (conv3x3-ReLU),
    2 w0 -> w0 -> w0, no batch norm (names fusion.conv1, fusion.conv2)."""

    def __init__(self, w0):
        super().__init__()
        self.conv1, self.conv2 = conv3(2 * w0, w0), conv3(w0, w0)

    def forward(self, x):
        return F.relu(self.conv2(F.relu(self.conv1(x))))


class NvsNet(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        cfg = full_cfg(cfg)
        self.cfg = cfg
        w = widths(cfg)
        s8 = cfg["size"] // 8
        flat = w[3] * s8 * s8
        n3 = 3 * cfg["points"]
        # encoder.1 .. encoder.4 (index 0 is unused so that names start at 1).
        self.encoder = nn.ModuleDict(
            {str(i + 1): EncoderStage(3 if i == 0 else w[i - 1], w[i], i < 3) for i in range(4)}
        )
        self.geometry = nn.Linear(flat, n3)
        # appearance = 0: the "no appearance" ablation, no head.
        self.appearance = nn.Linear(flat, cfg["appearance"]) if cfg["appearance"] > 0 else None
        dec_in = n3 + 9 if cfg["no_3d_latent"] else n3
        self.decoder_fc = nn.Linear(dec_in, (w[3] - cfg["appearance"]) * s8 * s8)
        transposed = cfg["upsampling"] == "bilinear_then_transposed"
        fused = cfg["background"] == "fused"
        self.decoder = nn.ModuleDict(
            {str(i + 1): UpBlock(w[3 - i], w[2 - i], transposed and i > 0, fused and i == 2) for i in range(3)}
        )
        if fused:
            self.background = BackgroundBlock(w[0])
            self.fusion = FusionBlock(w[0])
        self.output = nn.Conv2d(w[0], 3, 1, 1, 0, bias=True)
        self.drop = nn.Dropout(cfg["dropout"])

    def forward(self, images, backgrounds, rotations, perm):
        cfg = self.cfg
        w = widths(cfg)
        b, s8 = images.shape[0], cfg["size"] // 8
        n, a = cfg["points"], cfg["appearance"]
        h = images
        for i in range(4):
            h = self.encoder[str(i + 1)](h)
        flat = h.reshape(b, -1)
        g = self.drop(self.geometry(flat))
        points = g.reshape(b, n, 3)
        app = F.relu(self.drop(self.appearance(flat))) if a > 0 else None
        if cfg["no_3d_latent"]:
            latent = torch.cat([g, rotations.reshape(b, 9)], dim=1)
        else:
            # P' = P R^T: every point y = R p.
            latent = torch.matmul(points, rotations.transpose(1, 2)).reshape(b, 3 * n)
        d = F.relu(self.drop(self.decoder_fc(latent))).reshape(b, w[3] - a, s8, s8)
        if a > 0:
            app_sw = app[perm]
            tiled = app_sw[:, :, None, None].expand(b, a, s8, s8)
            z = torch.cat([d, tiled], dim=1)
        else:
            z = d
        for i in range(3):
            z = self.decoder[str(i + 1)](z)
        if cfg["background"] == "fused":
            bf = self.background(backgrounds)
            z = self.fusion(torch.cat([z, bf], dim=1))
        return self.output(z), points, app


def state_dict_ours(module):
    """state_dict without PyTorch's num_batches_tracked (we do not store it)."""
    return {k: v for k, v in module.state_dict().items() if not k.endswith("num_batches_tracked")}


def split_rows(out, inp, max_weight_bytes):
    """Row counts of our SplitLinear parts (src/model/nvs.rs SplitLinear::new);
    a single entry means the plain names are used."""
    max_rows = max((max_weight_bytes // 4) // max(inp, 1), 1)
    nparts = -(-out // max_rows)
    if nparts <= 1:
        return [out]
    rows = -(-out // nparts)
    parts, done = [], 0
    while done < out:
        r = min(rows, out - done)
        parts.append(r)
        done += r
    return parts


def split_state_dict(sd, max_weight_bytes):
    """Our names for a given storage-binding limit: the Linear heads whose weight
    exceeds it become `NAME.weight.part{k}` / `NAME.bias.part{k}` row blocks."""
    out = dict(sd)
    for name in ("geometry", "appearance", "decoder_fc"):
        wt, bs = sd[f"{name}.weight"], sd[f"{name}.bias"]
        rows = split_rows(wt.shape[0], wt.shape[1], max_weight_bytes)
        if len(rows) == 1:
            continue
        del out[f"{name}.weight"], out[f"{name}.bias"]
        for k, (wp, bp) in enumerate(zip(torch.split(wt, rows, 0), torch.split(bs, rows, 0))):
            out[f"{name}.weight.part{k}"] = wp.contiguous()
            out[f"{name}.bias.part{k}"] = bp.contiguous()
    return out


def merge_state_dict(sd):
    """The inverse of split_state_dict (PyTorch's NAME.weight = cat(parts, 0))."""
    out = {k: v for k, v in sd.items() if ".part" not in k}
    for name in ("geometry", "appearance", "decoder_fc"):
        for kind in ("weight", "bias"):
            parts = []
            while f"{name}.{kind}.part{len(parts)}" in sd:
                parts.append(sd[f"{name}.{kind}.part{len(parts)}"])
            if parts:
                out[f"{name}.{kind}"] = torch.cat(parts, 0)
    return out


# ----------------------------------------------------------------------------
# The perceptual ResNet-18 (torchvision layout, up to layer2) and the loss.


class BasicBlock(nn.Module):
    """torchvision.models.resnet.BasicBlock (same attribute names; torchvision
    itself is not installed here)."""

    expansion = 1

    def __init__(self, inplanes, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=False)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x):
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(out + identity)


class ResNetFeatures(nn.Module):
    """torchvision.models.ResNet's stem, layer1 and layer2 at width w (64 is
    resnet18); forward returns (relu1, layer1, layer2)."""

    def __init__(self, w=64):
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

    @staticmethod
    def from_state_dict(sd):
        """A frozen eval-mode network whose width is read from conv1.weight;
        tensors of later stages (layer3, fc, ...) are ignored."""
        net = ResNetFeatures(sd["conv1.weight"].shape[0])
        keep = {k: v for k, v in sd.items() if k.split(".")[0] in ("conv1", "bn1", "layer1", "layer2")}
        net.load_state_dict(keep, strict=False)
        return net.frozen()

    def frozen(self):
        self.eval()
        for p in self.parameters():
            p.requires_grad_(False)
        return self

    def train(self, mode=True):
        # Frozen: batch norm always in inference mode.
        return super().train(False)


# ----------------------------------------------------------------------------
# The perceptual MobileNetV2 trunk (the layout of tools/fetch_mobilenet.py's
# weights: tonylins' MobileNetV2 `features.*`, width multiplier 1).

# (expansion, output channels, stride) of features.1..17
MOBILENET_BLOCKS = [(1, 16, 1), (6, 24, 2), (6, 24, 1), (6, 32, 2), (6, 32, 1), (6, 32, 1),
                    (6, 64, 2), (6, 64, 1), (6, 64, 1), (6, 64, 1), (6, 96, 1), (6, 96, 1),
                    (6, 96, 1), (6, 160, 2), (6, 160, 1), (6, 160, 1), (6, 320, 1)]


class InvertedResidual(nn.Module):
    """features.i: [expand 1x1 + BN + ReLU6] + depthwise 3x3 + BN + ReLU6 +
    project 1x1 + BN, plus the input when stride is 1 and widths agree
    (`conv` is one nn.Sequential, so its indices are the file's names)."""

    def __init__(self, cin, cout, stride, t):
        super().__init__()
        hid = cin * t
        self.residual = stride == 1 and cin == cout
        layers = []
        if t != 1:
            layers += [nn.Conv2d(cin, hid, 1, 1, 0, bias=False), nn.BatchNorm2d(hid), nn.ReLU6()]
        layers += [nn.Conv2d(hid, hid, 3, stride, 1, groups=hid, bias=False), nn.BatchNorm2d(hid), nn.ReLU6(),
                   nn.Conv2d(hid, cout, 1, 1, 0, bias=False), nn.BatchNorm2d(cout)]
        self.conv = nn.Sequential(*layers)

    def forward(self, x):
        y = self.conv(x)
        return x + y if self.residual else y


class MobileNetV2Features(nn.Module):
    """The whole trunk features.0..18; forward returns the outputs of the
    blocks in `taps` (ascending), computing no block beyond the deepest."""

    def __init__(self, taps=(1, 3, 6)):
        super().__init__()
        self.taps = sorted(taps)
        feats = [nn.Sequential(nn.Conv2d(3, 32, 3, 2, 1, bias=False), nn.BatchNorm2d(32), nn.ReLU6())]
        cin = 32
        for t, cout, s in MOBILENET_BLOCKS:
            feats.append(InvertedResidual(cin, cout, s, t))
            cin = cout
        feats.append(nn.Sequential(nn.Conv2d(320, 1280, 1, 1, 0, bias=False), nn.BatchNorm2d(1280), nn.ReLU6()))
        self.features = nn.Sequential(*feats)

    def forward(self, x):
        out = []
        for i, f in enumerate(self.features):
            x = f(x)
            if i in self.taps:
                out.append(x)
            if i == self.taps[-1]:
                break
        return tuple(out)

    @staticmethod
    def from_state_dict(sd, taps=(1, 3, 6)):
        """A frozen eval-mode trunk; every tensor of the 19 blocks must be in
        `sd` and nothing else (strict load)."""
        net = MobileNetV2Features(taps)
        net.load_state_dict(sd, strict=True)
        return net.frozen()

    def frozen(self):
        self.eval()
        for p in self.parameters():
            p.requires_grad_(False)
        return self

    def train(self, mode=True):
        return super().train(False)


class NvsLoss(nn.Module):
    """total = pixel + perceptual; pixel "l1" = mean|o - t|, "l2" = mean (o - t)^2;
    perceptual (None, "code" or "paper") on a frozen ResNetFeatures or
    MobileNetV2Features (any module returning a tuple of feature maps): "code"
    = weight / T * sum of the T maps' mean L1 differences, "paper" = weight *
    mean squared difference of the deepest map."""

    def __init__(self, pixel="l1", perceptual=None, resnet=None, weight=2.0):
        super().__init__()
        if pixel not in ("l1", "l2"):
            raise ValueError(f"pixel loss {pixel!r}: use l1 or l2")
        if perceptual not in (None, "none", "code", "paper"):
            raise ValueError(f"perceptual loss {perceptual!r}: use code, paper or none")
        self.pixel = pixel
        self.kind = None if perceptual == "none" else perceptual
        self.weight = weight
        self.resnet = resnet
        if self.kind is not None and resnet is None:
            raise ValueError("a perceptual loss needs the ResNet")

    def forward(self, output, target):
        """Returns (total, pixel, perceptual) (perceptual is 0 without one)."""
        if self.pixel == "l1":
            pix = F.l1_loss(output, target)
        else:
            pix = F.mse_loss(output, target)
        if self.kind is None:
            per = torch.zeros((), dtype=output.dtype)
        else:
            fo = self.resnet(output)
            with torch.no_grad():
                ft = self.resnet(target)
            if self.kind == "code":
                per = self.weight / len(fo) * sum(F.l1_loss(a, b) for a, b in zip(fo, ft))
            else:
                per = self.weight * F.mse_loss(fo[-1], ft[-1])
        return pix + per, pix, per


def make_adam(params, lr=1e-3):
    """torch.optim.Adam with src/ops/adam.rs's defaults (no weight decay)."""
    return torch.optim.Adam(params, lr=lr, betas=ADAM_BETAS, eps=ADAM_EPS, weight_decay=0.0)
