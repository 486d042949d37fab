#!/usr/bin/python3
"""The training steps of bench/train_bench.cpp in PyTorch eager: one optimiser step (zero_grad,
forward, loss, backward, step) of each of the four stages, same sizes, same batches, same
optimisers, same thread counts, same timing rule, fp32 on the CPU. Prints the same TSV:
    stage preset threads batch ms_per_step samples_per_s

usage: train_bench.py CROSSGAIT_BINARY [--stage NAME] [--preset NAME] [--threads N]
       (reads the presets through `crossgait config show`)

Modules, and why each is what it is (the aim: an efficient eager implementation of the same
computation, not the clearest one):
  mae        reference_modules.MAE (facebookresearch/mae's code) with its attention replaced by
             timm's Attention as timm runs it on this PyTorch (1.13: no F.scaled_dot_product_
             attention; fused qkv, batched heads, q @ k^T, softmax, @ v). The reference's
             F.multi_head_attention_forward does the same maths with extra [N, B, D] transposes.
  ts         reference_modules.CausalCNNEncoder's parameters run through modules_bench.py's
             LeftPaddedCNN (fused torch._weight_norm, left padding only: the reference pads both
             sides and chomps, twice the work). The triplet loss encodes all K * B negatives in
             one pass as our C++ does (Franceschi's code runs the encoder once per negative) and
             cuts the windows with one gather per group, not a Python loop per window.
  fusion     batched-heads attention (modules_bench.py's Attention; the reference loops over
             heads) with dropout where our C++ has it; reference_modules.RefTwoLayer as the SupCon
             head; reference_modules.khosla_supcon (already vectorised).
  regressor  reference_modules.RefRegressor and F.mse_loss.
Optimisers as trainer.cpp's make_optimizer: Adam(W), no weight decay on tensors of ndim <= 1,
MAE betas (0.9, 0.95); zero_grad(set_to_none=True) and foreach=True (the faster settings here).
"""
import math
import os
import statistics
import subprocess
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "crossgait", "models"))
sys.path.insert(0, HERE)
import reference_modules as ref  # noqa: E402
from modules_bench import LeftPaddedCNN  # noqa: E402

# Samples per step (keep equal to kBatches in bench/train_bench.cpp).
BATCHES = {
    ("mae", "paper"): 1, ("mae", "small"): 16,
    ("ts", "paper"): 4, ("ts", "small"): 16,
    ("fusion", "paper"): 128, ("fusion", "small"): 256,
    ("regressor", "paper"): 1024, ("regressor", "small"): 1024,
}


# ------------------------------------------------------------------------------ timing ----
def seconds_of(step):
    start = time.perf_counter()
    step()
    return time.perf_counter() - start


def median_step_seconds(step):
    """Warm-up (2 steps, 1 if the first takes more than 1 s), then
    n = clamp(ceil(1.5 s / last warm-up step), 3, 25) steps timed one by one: the median."""
    last = seconds_of(step)
    if last <= 1.0:
        last = seconds_of(step)
    n = min(25, max(3, math.ceil(1.5 / max(last, 1e-9))))
    return statistics.median(seconds_of(step) for _ in range(n))


# ----------------------------------------------------------------------- optimisers ----
def param_groups(model, weight_decay):
    decay, no_decay = [], []
    for p in model.parameters():
        if p.requires_grad:
            (no_decay if p.dim() <= 1 else decay).append(p)
    groups = [{"params": decay, "weight_decay": weight_decay}]
    if no_decay:
        groups.append({"params": no_decay, "weight_decay": 0.0})
    return groups


def make_optimizer(model, hp, mae_betas=False):
    if hp["optimizer"] == "adam":  # L2 weight decay, one value for all groups (as the C++)
        groups = param_groups(model, float(hp["weight_decay"]))
        for g in groups:
            g["weight_decay"] = float(hp["weight_decay"])
        return torch.optim.Adam(groups, lr=float(hp["lr"]), foreach=True)
    betas = (0.9, 0.95) if mae_betas else (0.9, 0.999)
    return torch.optim.AdamW(param_groups(model, float(hp["weight_decay"])), lr=float(hp["lr"]),
                             betas=betas, foreach=True)


def train_step(model, optimizer, loss_fn):
    def step():
        loss = loss_fn()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        loss.item()
    model.train()
    return step


# ------------------------------------------------------------------------------- MAE ----
class TimmAttention(nn.Module):
    """timm's Attention (the non-fused path, the only one on PyTorch 1.13)."""

    def __init__(self, dim, heads):
        super().__init__()
        self.heads, self.scale = heads, (dim // heads) ** -0.5
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)
        a = (q @ k.transpose(-2, -1) * self.scale).softmax(-1)
        return self.proj((a @ v).transpose(1, 2).reshape(b, n, d))


def mae_step(c, batch):
    v = c["vision"]
    mae = ref.MAE(v["image_size"], v["patch_size"], v["embed_dim"], v["depth"], v["num_heads"],
                  v["decoder_embed_dim"], v["decoder_depth"], v["decoder_num_heads"],
                  v["mlp_ratio"], v["norm_pix_loss"])
    for blk in list(mae.blocks) + list(mae.decoder_blocks):
        blk.attn = TimmAttention(blk.attn.qkv.in_features, blk.attn.heads)
    L = (v["image_size"] // v["patch_size"]) ** 2
    images = torch.randn(batch, 3, v["image_size"], v["image_size"])

    def loss():
        noise = torch.rand(batch, L)
        latent, mask, ids_restore = mae.forward_encoder(images, v["mask_ratio"], noise)
        pred = mae.forward_decoder(latent, ids_restore)
        return mae.forward_loss(images, pred, mask, v["norm_pix_loss"])
    return train_step(mae, make_optimizer(mae, c["train"]["mae"], mae_betas=True), loss)


# -------------------------------------------------------------------------------- TS ----
def cut(series, index, begin, length):
    """Windows series[index[j], :, begin[j]:begin[j] + length] as [len(index), C, length]."""
    src = series[index]
    pos = (begin.view(-1, 1, 1) + torch.arange(length).view(1, 1, -1)).expand(-1, src.shape[1], -1)
    return torch.gather(src, 2, pos)


def ts_step(c, batch):
    t = c["ts"]
    encoder = LeftPaddedCNN(ref.CausalCNNEncoder(
        t["input_channels"], t["channels"], t["depth"], t["reduced_size"], t["out_dim"],
        t["kernel_size"], t["dilation_base"], t["leaky_relu_slope"]))
    T, K, B = t["window"], t["triplet_negatives"], batch
    series = torch.randn(B, t["input_channels"], T)
    # The lengths pinned as in train_bench.cpp (about their expected values); offsets random.
    P, A = T // 2, (3 * T) // 4
    rows = torch.arange(B)

    def loss():
        anchor_begin = torch.randint(0, T - A + 1, (B,))
        positive_begin = anchor_begin + torch.randint(0, A - P + 1, (B,))
        negative_series = torch.randint(0, B, (K * B,))  # row k * B + j: negative k of anchor j
        negative_begin = torch.randint(0, T - P + 1, (K * B,))
        za = encoder(cut(series, rows, anchor_begin, A))
        zp = encoder(cut(series, rows, positive_begin, P))
        zn = encoder(cut(series, negative_series, negative_begin, P)).view(K, B, -1)
        first = -F.logsigmoid((za * zp).sum(-1)).mean()
        return first + (-F.logsigmoid(-(za.unsqueeze(0) * zn).sum(-1)).mean(1)).sum() / K
    return train_step(encoder, make_optimizer(encoder, c["train"]["ts"]), loss)


# ---------------------------------------------------------------------------- fusion ----
class FusionBlock(nn.Module):
    """Post-norm attention block of cross_attention_fusion.cpp, dropout at the same places."""

    def __init__(self, d, dkv, f):
        super().__init__()
        self.attn = ref.RefAttention(d, dkv, f["num_heads"], f["head_dim"], batched=True)
        eps = float(f["layer_norm_eps"])  # YAML 1.1 reads 1e-05 as a string
        self.n1, self.n2 = nn.LayerNorm(d, eps=eps), nn.LayerNorm(d, eps=eps)
        self.f1, self.f2 = nn.Linear(d, f["ffn_dim"]), nn.Linear(f["ffn_dim"], d)
        self.drop = nn.Dropout(float(f["dropout"]))

    def forward(self, x, kv):
        y = self.n1(x + self.drop(self.attn(x, kv)))
        return self.n2(y + self.drop(self.f2(self.drop(F.relu(self.f1(y))))))


class FusionStage(nn.Module):
    def __init__(self, d, de, f):
        super().__init__()
        self.cross = FusionBlock(d, de, f)
        self.blocks = nn.ModuleList([FusionBlock(d, d, f) for _ in range(f["num_self_attention"])])
        self.head = ref.RefTwoLayer(d, f["projection_hidden"], f["projection_dim"])

    def forward(self, z_ts, z_img):
        x = self.cross(z_ts.unsqueeze(1), z_img)
        for b in self.blocks:
            x = b(x, x)
        return self.head(x.squeeze(1))


def fusion_step(c, batch):
    v, t, f = c["vision"], c["ts"], c["fusion"]
    model = FusionStage(t["out_dim"], v["embed_dim"], f)
    L = (v["image_size"] // v["patch_size"]) ** 2
    z_ts = torch.randn(batch, t["out_dim"])
    z_img = torch.randn(batch, 1 + int(L * (1 - v["mask_ratio"])), v["embed_dim"])
    labels = torch.randint(0, 5, (batch,))

    def loss():
        return ref.khosla_supcon(model(z_ts, z_img), labels, float(f["temperature"]),
                                 float(f["base_temperature"]))
    return train_step(model, make_optimizer(model, c["train"]["fusion"]), loss)


# ------------------------------------------------------------------------- regressor ----
def regressor_step(c, batch):
    model = ref.RefRegressor(c["ts"]["out_dim"], c["regressor"]["hidden"])
    z, y = torch.randn(batch, c["ts"]["out_dim"]), torch.rand(batch, 2)
    return train_step(model, make_optimizer(model, c["train"]["regressor"]),
                      lambda: F.mse_loss(model(z), y))


STAGES = [("mae", mae_step), ("ts", ts_step), ("fusion", fusion_step),
          ("regressor", regressor_step)]


def main():
    args = sys.argv[1:]
    if not args or len(args) % 2 == 0:
        sys.exit(__doc__.split("\n\n")[1])
    binary, flags = args[0], dict(zip(args[1::2], args[2::2]))
    if set(flags) - {"--stage", "--preset", "--threads"}:
        sys.exit(__doc__.split("\n\n")[1])
    torch.manual_seed(0)
    print("# stage\tpreset\tthreads\tbatch\tms_per_step\tsamples_per_s", flush=True)
    for stage, make in STAGES:
        if flags.get("--stage", stage) != stage:
            continue
        for preset in ["paper", "small"]:
            if flags.get("--preset", preset) != preset:
                continue
            c = yaml.safe_load(subprocess.check_output([binary, "config", "show", "--preset", preset]))
            batch = BATCHES[(stage, preset)]
            step = make(c, batch)
            for threads in [1, 2]:
                if int(flags.get("--threads", threads)) != threads:
                    continue
                torch.set_num_threads(threads)
                s = median_step_seconds(step)
                print(f"{stage}\t{preset}\t{threads}\t{batch}\t{s * 1e3:.3f}\t{batch / s:.2f}",
                      flush=True)


if __name__ == "__main__":
    main()
