"""An independent PyTorch implementation of lodestar's GAN (PathGAN tag 2.0 architecture, single
residuals), used to check lodestar's Candle model: it loads lodestar's safetensors files by name
(strictly: every tensor of the module tree, nothing else), runs the same inputs, and compares
outputs (eval mode) and gradients (one loss, train mode) with what lodestar computed.

Usage: gan_reference.py DIR WIDTH f32|f64

In f32 only the eval-mode outputs are compared (1e-4): float32 summation order differs between the
two libraries and is amplified through train-mode BatchNorm backward at tiny widths. In f64 the
outputs and every gradient must agree to 1e-7 relative, which no structural difference survives."""

import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file

torch.use_deterministic_algorithms(True)
torch.set_num_threads(1)


def s(c, width):
    return max(1, c * width // 64)


class ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Conv2d(c, c, 3, 1, 1)
        self.bn1 = nn.BatchNorm2d(c)
        self.prelu = nn.PReLU()
        self.conv2 = nn.Conv2d(c, c, 3, 1, 1)
        self.bn2 = nn.BatchNorm2d(c)

    def forward(self, x):
        y = self.prelu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


class Stage(nn.Module):
    """Optional halving conv (or transposed doubling conv) + BN + ReLU, then two ResBlocks."""

    def __init__(self, c_in, c_out, mode):
        super().__init__()
        self.mode = mode
        if mode == "down":
            self.conv = nn.Conv2d(c_in, c_out, 4, 2, 1)
            self.bn = nn.BatchNorm2d(c_out)
        elif mode == "up":
            self.conv = nn.ConvTranspose2d(c_in, c_out, 4, 2, 1)
            self.bn = nn.BatchNorm2d(c_out)
        self.res0 = ResBlock(c_out)
        self.res1 = ResBlock(c_out)

    def forward(self, x):
        if self.mode != "none":
            x = F.relu(self.bn(self.conv(x)))
        return self.res1(self.res0(x))


class Up0(nn.Module):
    def __init__(self, c_in, c_out):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3, 1, 1)
        self.bn = nn.BatchNorm2d(c_out)
        self.res0 = ResBlock(c_out)
        self.res1 = ResBlock(c_out)

    def forward(self, x):
        return self.res1(self.res0(F.relu(self.bn(self.conv(x)))))


class Generator(nn.Module):
    def __init__(self, w):
        super().__init__()
        h = s(64, w)
        self.map_in = nn.Conv2d(3, s(16, w), 3, 1, 1)
        self.point_in = nn.Conv2d(3, s(16, w), 3, 1, 1)
        self.noise_in = nn.Conv2d(1, s(32, w), 3, 1, 1)
        self.down0 = Stage(2 * s(16, w) + s(32, w), h, "none")
        self.down1 = Stage(h, 2 * h, "down")
        self.down2 = Stage(2 * h, 4 * h, "down")
        self.down3 = Stage(4 * h, 8 * h, "down")
        self.up3 = Stage(8 * h, 4 * h, "up")
        self.up2 = Stage(4 * h, 2 * h, "up")
        self.up1 = Stage(2 * h, h, "up")
        self.up0 = Up0(2 * h, h // 2)
        self.out = nn.Conv2d(h // 2, 3, 1)

    def forward(self, m, p, n):
        x = torch.cat([F.relu(self.map_in(m)), F.relu(self.point_in(p)), F.relu(self.noise_in(n))], 1)
        d0 = self.down0(x)
        y = self.up1(self.up2(self.up3(self.down3(self.down2(self.down1(d0))))))
        return torch.tanh(self.out(self.up0(torch.cat([y, d0], 1))))


class SelfAttention(nn.Module):
    def __init__(self, c):
        super().__init__()
        c8 = max(1, c // 8)
        self.query = nn.Conv2d(c, c8, 1)
        self.key = nn.Conv2d(c, c8, 1)
        self.value = nn.Conv2d(c, c, 1)
        self.gamma = nn.Parameter(torch.zeros(1))

    def forward(self, x):
        b, c, h, w = x.shape
        q = self.query(x).view(b, -1, h * w).permute(0, 2, 1)
        k = self.key(x).view(b, -1, h * w)
        attn = torch.softmax(torch.bmm(q, k), dim=-1)
        v = self.value(x).view(b, c, h * w)
        out = torch.bmm(v, attn.permute(0, 2, 1)).view(b, c, h, w)
        return self.gamma * out + x


class ConvBn(nn.Module):
    def __init__(self, c_in, c_out, bn=True):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 4, 2, 1)
        if bn:
            self.bn = nn.BatchNorm2d(c_out)
        self.has_bn = bn

    def forward(self, x):
        x = self.conv(x)
        return self.bn(x) if self.has_bn else x


class Discriminator(nn.Module):
    def __init__(self, kind, w):
        super().__init__()
        a, b = (s(32, w), s(32, w)) if kind == "map" else (s(48, w), s(16, w))
        h = s(64, w)
        self.in_a = ConvBn(3, a)
        self.in_b = ConvBn(3, b, bn=False)
        self.attn_a = SelfAttention(a)
        self.attn_b = SelfAttention(b)
        self.down1 = ConvBn(a + b, 2 * h)
        self.down2 = ConvBn(2 * h, 4 * h)
        self.attn3 = SelfAttention(4 * h)
        self.down3 = ConvBn(4 * h, 8 * h)
        self.out = nn.Conv2d(8 * h, 1, 4)

    def forward(self, cond, roi):
        lr = lambda t: F.leaky_relu(t, 0.2)
        x = torch.cat([self.attn_a(lr(self.in_a(cond))), self.attn_b(lr(self.in_b(roi)))], 1)
        x = self.attn3(lr(self.down2(lr(self.down1(x)))))
        return self.out(lr(self.down3(x))).flatten()


def load(model, path, dtype):
    model = model.to(dtype)
    state = load_file(path)
    missing, unexpected = model.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    assert not missing and not unexpected, f"{path}: missing {missing}, unexpected {unexpected}"
    return model


def bce(logits, target):
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, target))


def close(name, got, want, atol, rtol=0.0):
    err = (got - want).abs().max().item()
    scale = want.abs().max().item()
    ok = err <= atol + rtol * scale
    print(f"{'ok ' if ok else 'BAD'} {name}: max |torch - lodestar| = {err:.3e} (scale {scale:.3e})")
    return ok


def main(d, width, precision):
    dtype = torch.float64 if precision == "f64" else torch.float32
    g = load(Generator(width), f"{d}/generator.safetensors", dtype)
    dm = load(Discriminator("map", width), f"{d}/d_map.safetensors", dtype)
    dp = load(Discriminator("point", width), f"{d}/d_point.safetensors", dtype)
    x = load_file(f"{d}/inputs.safetensors")
    want = load_file(f"{d}/outputs.safetensors")
    out_tol = 1e-9 if precision == "f64" else 1e-4
    ok = True
    with torch.no_grad():
        for m in (g, dm, dp):
            m.eval()
        ok &= close("generator (eval)", g(x["map"], x["point"], x["noise"]), want["fake"], out_tol)
        ok &= close("d_map (eval)", dm(x["map"], x["roi"]), want["d_map"], out_tol)
        ok &= close("d_point (eval)", dp(x["point"], x["roi"]), want["d_point"], out_tol)
    if precision == "f32":
        if not ok:
            sys.exit(1)
        print("torch reference: all outputs and gradients match (f32: outputs)")
        return
    # One loss in train mode: D_map's loss on real and generated regions; gradients of G and D_map.
    for m in (g, dm):
        m.train()
    fake = g(x["map"], x["point"], x["noise"])
    loss = 0.5 * (bce(dm(x["map"], x["roi"]), 1.0) + bce(dm(x["map"], fake), 0.0))
    loss.backward()
    ok &= close("loss (train)", loss.detach(), want["loss"], 1e-12)
    grads = load_file(f"{d}/grads.safetensors")
    for prefix, model in (("generator", g), ("d_map", dm)):
        for name, p in model.named_parameters():
            key = f"{prefix}/{name}"
            assert key in grads, f"lodestar gave no gradient for {key}"
            ok &= close(f"grad {key}", p.grad, grads[key], 1e-12, 1e-7)
    if not ok:
        sys.exit(1)
    print("torch reference: all outputs and gradients match")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3])
