#!/usr/bin/python3
"""The runtime engine's pipeline (crossgait/runtime/engine.cpp) in PyTorch eager, for
`crossgait bench runtime`, which runs this script and prints its figures beside the C++ engine's.

usage: runtime_bench.py --config CONFIG_YAML --threads N --precision fp32|bf16|int8
                        --ticks N --fresh-ticks N --repeats N

Same sizes (read from the config the C++ side measures), fresh random weights, batch 1,
inference mode, the same timing as runtime_bench.cpp: warm-up (50 cached ticks, 3 fresh), then
per repetition `ticks` ticks with cached vision and `fresh-ticks` ticks with a new camera frame
each; every figure is the median over the repetitions of that repetition's percentile. Prints
"key value" lines (ms, MiB) as the C++ side does.

What a tick does, as the engine: the 4 s window of the last IMU/joint samples resampled to the
model's rate (np.interp per channel, from fixed-size rings), normalised; the causal CNN; the
fusion with the image keys/values cached per frame; the regressor; the dynamic window. A fresh
frame adds: the 640 x 480 frame's bottom-centre crop, resize, ImageNet normalisation, the seeded
masking noise, the ViT encoder and the cross-attention K/V. Modules (an efficient eager
implementation of the same architecture): reference_modules.MAE's encoder with timm's batched
Attention (train_bench.TimmAttention), modules_bench.LeftPaddedCNN over
reference_modules.CausalCNNEncoder, reference_modules.RefFusion with batched heads,
reference_modules.RefRegressor; with the engine's inference shortcuts (the same maths): the
weight norm folded once and the convolution taps that only read the causal padding dropped
(FoldedCNN); the chained self-attention on its single token computed as one Linear,
out_proj . v_proj (a softmax over one key is exactly 1); only the kept patches normalised and embedded (as a
Linear over flattened patches). Threads as the engine: the encoder (and the image K/V) on
--threads, the tick on one (the calling thread's OpenMP team, as omp_set_num_threads).
Precisions as the C++ engine: bf16 = the encoder's Linear layers, the patch embedding and the
image K/V projection, and their inputs, in bfloat16; int8 = torch.ao dynamic quantisation of
those Linear layers with per-channel int8 weights (per_channel_dynamic_qconfig) on the FBGEMM
engine if present, else oneDNN.
"""
import argparse
import ctypes
import math
import os
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "crossgait", "models"))
sys.path.insert(0, HERE)
import reference_modules as ref  # noqa: E402
from modules_bench import Fusion  # noqa: E402
from train_bench import TimmAttention  # noqa: E402

MEAN = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1)


class Ring:
    """The last `capacity` samples of a stream, preallocated (as the engine's rings)."""

    def __init__(self, width, capacity=8192):
        self.t = np.zeros(capacity)
        self.v = np.zeros((capacity, width))
        self.n = 0
        self.cap = capacity

    def push(self, t, values):
        i = self.n % self.cap
        self.t[i] = t
        self.v[i] = values
        self.n += 1

    def window(self, grid, out):  # out [width, T]: each channel interpolated on the grid
        count = min(self.n, self.cap)
        need = min(count, 2 * len(grid) * 8 + 2)  # enough samples to cover the window
        idx = (np.arange(self.n - need, self.n)) % self.cap
        t, v = self.t[idx], self.v[idx]
        for c in range(out.shape[0]):
            out[c] = np.interp(grid, t, v[:, c])


class FoldedCNN(nn.Module):
    """modules_bench.LeftPaddedCNN with each weight norm computed once and the taps whose offset
    (k - 1 - j) * dilation reaches past the window's start dropped, as the engine does."""

    def __init__(self, ref_cnn, window):
        super().__init__()
        self.ref = ref_cnn
        self.convs = []  # per block: (weight, bias, dilation, left padding) for conv1, conv2
        for b in ref_cnn.blocks:
            convs = []
            for c in (b.conv1, b.conv2):
                w = torch._weight_norm(c.weight_v, c.weight_g, 0).detach()
                d, k = c.dilation[0], c.kernel_size[0]
                first = next(j for j in range(k) if (k - 1 - j) * d < window)
                convs.append((w[:, :, first:].contiguous(), c.bias, d, (k - 1 - first) * d))
            self.convs.append(convs)

    def forward(self, x):
        for b, convs in zip(self.ref.blocks, self.convs):
            y = x
            for w, bias, d, pad in convs:
                y = F.leaky_relu(F.conv1d(F.pad(y, (pad, 0)) if pad else y, w, bias, dilation=d), b.slope)
            x = y + (x if b.residual is None else b.residual(x))
        return self.ref.linear(torch.amax(x, 2))


def fold_single_token(blk):
    """A fusion block on one token attending to itself: out_proj(v_proj(x)) as one Linear."""
    o, v = blk.attn.out_proj, blk.attn.v_proj
    value_out = nn.Linear(v.in_features, o.out_features)
    with torch.no_grad():
        value_out.weight.copy_(o.weight @ v.weight)
        value_out.bias.copy_(o.weight @ v.bias + o.bias)
    return value_out


def single_token_block(blk, value_out, x):
    x = blk.norm1(x + value_out(x))
    return blk.norm2(x + blk.ffn2(F.relu(blk.ffn1(x))))


def with_precision(module, precision):
    if precision == "bf16":
        return module.to(torch.bfloat16)
    if precision == "int8":  # quantize_dynamic swaps children only: wrap, so a bare Linear is swapped too
        return torch.ao.quantization.quantize_dynamic(
            nn.Sequential(module), {nn.Linear: torch.ao.quantization.per_channel_dynamic_qconfig},
            dtype=torch.qint8)[0]
    return module


class Pipeline:
    def __init__(self, c, precision):
        v, ts, f, w = c["vision"], c["ts"], c["fusion"], c["window"]
        self.v, self.ts, self.window_cfg = v, ts, w
        mae = ref.MAE(v["image_size"], v["patch_size"], v["embed_dim"], v["depth"], v["num_heads"],
                      v["decoder_embed_dim"], v["decoder_depth"], v["decoder_num_heads"],
                      v["mlp_ratio"], v["norm_pix_loss"])
        for blk in mae.blocks:
            blk.attn = TimmAttention(blk.attn.qkv.in_features, blk.attn.heads)
        mae.eval()
        p = v["patch_size"]
        patch = nn.Linear(3 * p * p, v["embed_dim"])
        with torch.no_grad():
            patch.weight.copy_(mae.patch_embed.proj.weight.flatten(1))
            patch.bias.copy_(mae.patch_embed.proj.bias)
        self.fusion = Fusion(ts["out_dim"], v["embed_dim"], f).eval()
        a = self.fusion.cross.attn
        kv = nn.Linear(v["embed_dim"], 2 * a.heads * a.hd)
        with torch.no_grad():
            kv.weight.copy_(torch.cat([a.k_proj.weight, a.v_proj.weight]))
            kv.bias.copy_(torch.cat([a.k_proj.bias, a.v_proj.bias]))
        self.dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        if precision == "int8":
            engines = torch.backends.quantized.supported_engines
            torch.backends.quantized.engine = "fbgemm" if "fbgemm" in engines else "onednn"
        self.mae = with_precision(mae, precision)
        self.patch = with_precision(patch, precision)
        self.kv_proj = with_precision(kv, precision)
        self.value_out = [fold_single_token(b) for b in self.fusion.self_blocks]
        self.ratio = 0.0 if v["mask_at_inference"] == "none" else float(v["mask_ratio"])
        self.patches = (v["image_size"] // v["patch_size"]) ** 2
        self.cnn = FoldedCNN(ref.CausalCNNEncoder(
            ts["input_channels"], ts["channels"], ts["depth"], ts["reduced_size"], ts["out_dim"],
            ts["kernel_size"], ts["dilation_base"], ts["leaky_relu_slope"]), ts["window"]).eval()
        self.regressor = ref.RefRegressor(ts["out_dim"], c["regressor"]["hidden"]).eval()
        C, T = ts["input_channels"], ts["window"]
        self.mean = np.zeros((C, 1), dtype=np.float32)
        self.mean[2] = 9.81
        self.inv_std = np.full((C, 1), 0.5, dtype=np.float32)
        self.raw = np.zeros((C, T))
        self.imu, self.joints = Ring(6), Ring(C - 6)
        self.rate, self.T = float(ts["sample_rate_hz"]), T
        self.kv = None
        self.gait = None

    def encode(self, frame, stamp):
        v = self.v
        crop = v["crop"]
        h, w = frame.shape[:2]
        square = frame[h - crop:, (w - crop) // 2:(w - crop) // 2 + crop]
        x = torch.from_numpy(np.ascontiguousarray(square)).permute(2, 0, 1)  # uint8 [3, S, S]
        if crop != v["image_size"]:  # INTER_AREA at an integer factor is a mean over blocks
            x = F.adaptive_avg_pool2d(x.float(), v["image_size"])
        g = torch.Generator().manual_seed(int(round(stamp * 1e9)))
        noise = torch.rand(1, self.patches, generator=g)
        mae, p, side = self.mae, v["patch_size"], v["image_size"] // v["patch_size"]
        patches = x.reshape(1, 3, side, p, side, p).permute(0, 2, 4, 1, 3, 5).reshape(1, side * side, 3 * p * p)
        pos = mae.pos_embed[:, 1:, :]
        if self.ratio > 0:  # embedding is per patch: mask first, embed the kept ones
            keep = torch.argsort(noise, dim=1)[:, :int(self.patches * (1 - self.ratio))]
            patches = torch.gather(patches, 1, keep.unsqueeze(-1).expand(-1, -1, patches.shape[2]))
            pos = torch.gather(pos, 1, keep.unsqueeze(-1).expand(-1, -1, pos.shape[2]))
        # Normalised after the masking, only the kept patches, as the engine does:
        # (x / 255 - mean) / std per channel, each patch's values channel-major.
        scale = (1.0 / (255.0 * STD)).reshape(3).repeat_interleave(p * p)
        shift = (-MEAN / STD).reshape(3).repeat_interleave(p * p)
        patches = (patches.float() * scale + shift).to(self.dtype)
        z = self.patch(patches) + pos
        z = torch.cat(((mae.cls_token + mae.pos_embed[:, :1, :]), z), dim=1)
        for blk in mae.blocks:
            z = blk(z)
        tokens = mae.norm(z)
        a = self.fusion.cross.attn
        m = tokens.shape[1]
        k, vv = self.kv_proj(tokens).float().view(1, m, 2, a.heads, a.hd).permute(2, 0, 3, 1, 4)
        self.kv = (k, vv)

    def cross_cached(self, x):
        blk = self.fusion.cross
        a = blk.attn
        q = a.q_proj(x).view(1, 1, a.heads, a.hd).transpose(1, 2)
        k, v = self.kv
        o = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(a.hd), -1) @ v
        x = blk.norm1(x + a.out_proj(o.transpose(1, 2).reshape(1, 1, a.heads * a.hd)))
        return blk.norm2(x + blk.ffn2(F.relu(blk.ffn1(x))))

    def tick(self, now):
        grid = now - (self.T - 1 - np.arange(self.T)) / self.rate
        self.imu.window(grid, self.raw[:6])
        self.joints.window(grid, self.raw[6:])
        x = torch.from_numpy(((self.raw - self.mean) * self.inv_std).astype(np.float32)).unsqueeze(0)
        z = self.cross_cached(self.cnn(x).unsqueeze(1))
        for b, value_out in zip(self.fusion.self_blocks, self.value_out):
            z = single_token_block(b, value_out, z)
        g = self.regressor(z.squeeze(1))[0].tolist()
        w = self.window_cfg
        lo = (w["step_height_min"], w["hip_splay_min"])
        hi = (w["step_height_max"], w["hip_splay_max"])
        rate = (w["max_step_height_change"], w["max_hip_splay_change"])
        if self.gait is None:
            self.gait = [min(max(g[i], lo[i]), hi[i]) for i in range(2)]
        else:
            self.gait = [min(max(min(max(g[i], self.gait[i] - rate[i]), self.gait[i] + rate[i]), lo[i]), hi[i])
                         for i in range(2)]
        return self.gait


class Sensors:  # IMU 200 Hz, joints 100 Hz, the signals of runtime_bench.cpp
    def __init__(self):
        self.imu_i, self.joints_i = 0, 0

    def feed(self, p, until):
        while self.imu_i / 200 <= until:
            t = self.imu_i / 200
            p.imu.push(t, [0.3 * math.sin(5 * t), 0.1 * math.cos(t), 9.81 + math.sin(11 * t),
                           0.2 * math.cos(3 * t), 0.0, 0.05])
            self.imu_i += 1
        while self.joints_i / 100 <= until:
            t = self.joints_i / 100
            p.joints.push(t, [5 * math.sin(2 * t + j) + j for j in range(p.joints.v.shape[1])])
            self.joints_i += 1


GOMP = ctypes.CDLL("libgomp.so.1")


def use_threads(n):  # the calling thread's OpenMP team, as the engine sets it
    torch.get_num_threads()
    GOMP.omp_set_num_threads(n)


def percentile(v, q):  # nearest rank, as runtime_bench.cpp
    v = sorted(v)
    return v[min(max(math.ceil(q / 100 * len(v)), 1), len(v)) - 1]


def status_mib(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return float(line.split()[1]) / 1024
    return float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--threads", type=int, required=True)
    ap.add_argument("--precision", choices=["fp32", "bf16", "int8"], required=True)
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--fresh-ticks", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    with open(a.config) as f:
        c = yaml.safe_load(f)
    c["fusion"]["layer_norm_eps"] = float(c["fusion"]["layer_norm_eps"])  # YAML 1.1 reads 1e-05 as a string
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(8)]
    with torch.inference_mode():
        p = Pipeline(c, a.precision)
        sensors = Sensors()
        t = c["ts"]["window"] / c["ts"]["sample_rate_hz"] + 0.5
        sensors.feed(p, t)
        frame_index = 0
        use_threads(a.threads)
        p.encode(frames[0], t)
        frame_index += 1
        period = 1.0 / c["runtime"]["control_rate_hz"]

        def cached_tick():
            nonlocal t
            t += period
            sensors.feed(p, t)
            start = time.perf_counter()
            use_threads(1)
            p.tick(t)
            return (time.perf_counter() - start) * 1e3

        def fresh_tick():
            nonlocal t, frame_index
            t += period
            sensors.feed(p, t)
            start = time.perf_counter()
            use_threads(a.threads)
            p.encode(frames[frame_index % len(frames)], t)
            frame_index += 1
            vision = (time.perf_counter() - start) * 1e3
            use_threads(1)
            p.tick(t)
            return (time.perf_counter() - start) * 1e3, vision

        for _ in range(50):
            cached_tick()
        for _ in range(3):
            fresh_tick()
        runs = []
        for _ in range(a.repeats):
            cached = [cached_tick() for _ in range(a.ticks)]
            fresh, vision = zip(*[fresh_tick() for _ in range(a.fresh_ticks)])
            runs.append({"cached_p50": percentile(cached, 50), "cached_p99": percentile(cached, 99),
                         "cached_max": percentile(cached, 100), "fresh_p50": percentile(fresh, 50),
                         "fresh_p99": percentile(fresh, 99), "fresh_max": percentile(fresh, 100),
                         "vision_p50": percentile(vision, 50)})
    for key in runs[0]:
        print(key, statistics.median(r[key] for r in runs))
    print("rss_mib", status_mib("VmRSS:"))
    print("peak_rss_mib", status_mib("VmHWM:"))


if __name__ == "__main__":
    main()
