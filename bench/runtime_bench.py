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
reference_modules.CausalCNNEncoder, modules_bench.Fusion's batched-heads blocks,
reference_modules.RefRegressor; with the engine's two inference shortcuts (the same maths): the
weight norm folded once (FoldedCNN) and the chained self-attention on its single token computed
as out_proj(v_proj(x)) (a softmax over one key is exactly 1). Precisions as the C++ engine: bf16 = the encoder and its input in
bfloat16; int8 = torch.ao dynamic quantisation of the encoder's Linear layers with per-channel
int8 weights (per_channel_dynamic_qconfig) on the FBGEMM engine if present, else oneDNN.
"""
import argparse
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
    """modules_bench.LeftPaddedCNN with each weight norm computed once, as the engine does."""

    def __init__(self, ref_cnn):
        super().__init__()
        self.ref = ref_cnn
        self.weights = [[torch._weight_norm(c.weight_v, c.weight_g, 0).detach() for c in (b.conv1, b.conv2)]
                        for b in ref_cnn.blocks]

    def forward(self, x):
        for b, weights in zip(self.ref.blocks, self.weights):
            y = x
            for conv, w in zip((b.conv1, b.conv2), weights):
                d, k = conv.dilation[0], conv.kernel_size[0]
                y = F.leaky_relu(F.conv1d(F.pad(y, ((k - 1) * d, 0)), w, conv.bias, dilation=d), b.slope)
            x = y + (x if b.residual is None else b.residual(x))
        return self.ref.linear(torch.amax(x, 2))


def single_token_block(blk, x):
    """modules_bench.FusionBlock on one token attending to itself: out_proj(v_proj(x))."""
    x = blk.n1(x + blk.attn.o(blk.attn.v(x)))
    return blk.n2(x + blk.f2(F.relu(blk.f1(x))))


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
        self.dtype = torch.float32
        if precision == "bf16":
            mae = mae.to(torch.bfloat16)
            self.dtype = torch.bfloat16
        elif precision == "int8":
            engines = torch.backends.quantized.supported_engines
            torch.backends.quantized.engine = "fbgemm" if "fbgemm" in engines else "onednn"
            mae = torch.ao.quantization.quantize_dynamic(
                mae, {nn.Linear: torch.ao.quantization.per_channel_dynamic_qconfig}, dtype=torch.qint8)
        self.mae = mae
        self.ratio = 0.0 if v["mask_at_inference"] == "none" else float(v["mask_ratio"])
        self.patches = (v["image_size"] // v["patch_size"]) ** 2
        self.cnn = FoldedCNN(ref.CausalCNNEncoder(
            ts["input_channels"], ts["channels"], ts["depth"], ts["reduced_size"], ts["out_dim"],
            ts["kernel_size"], ts["dilation_base"], ts["leaky_relu_slope"])).eval()
        self.fusion = Fusion(ts["out_dim"], v["embed_dim"], f).eval()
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
        x = torch.from_numpy(np.ascontiguousarray(square)).permute(2, 0, 1).float() / 255.0
        if crop != v["image_size"]:  # INTER_AREA at an integer factor is a mean over blocks
            x = F.adaptive_avg_pool2d(x, v["image_size"])
        x = ((x - MEAN) / STD).unsqueeze(0).to(self.dtype)
        g = torch.Generator().manual_seed(int(round(stamp * 1e9)))
        noise = torch.rand(1, self.patches, generator=g)
        tokens = self.mae.forward_encoder(x, self.ratio, noise)[0].float()
        a = self.fusion.cross.attn
        m = tokens.shape[1]
        self.kv = (a.k(tokens).view(1, m, a.h, a.hd).transpose(1, 2),
                   a.v(tokens).view(1, m, a.h, a.hd).transpose(1, 2))

    def cross_cached(self, x):
        blk = self.fusion.cross
        a = blk.attn
        q = a.q(x).view(1, 1, a.h, a.hd).transpose(1, 2)
        k, v = self.kv
        o = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(a.hd), -1) @ v
        x = blk.n1(x + a.o(o.transpose(1, 2).reshape(1, 1, a.h * a.hd)))
        return blk.n2(x + blk.f2(F.relu(blk.f1(x))))

    def tick(self, now):
        grid = now - (self.T - 1 - np.arange(self.T)) / self.rate
        self.imu.window(grid, self.raw[:6])
        self.joints.window(grid, self.raw[6:])
        x = torch.from_numpy(((self.raw - self.mean) * self.inv_std).astype(np.float32)).unsqueeze(0)
        z = self.cross_cached(self.cnn(x).unsqueeze(1))
        for b in self.fusion.blocks:
            z = single_token_block(b, z)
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
        p.encode(frames[0], t)
        frame_index += 1
        period = 1.0 / c["runtime"]["control_rate_hz"]

        def cached_tick():
            nonlocal t
            t += period
            sensors.feed(p, t)
            start = time.perf_counter()
            p.tick(t)
            return (time.perf_counter() - start) * 1e3

        def fresh_tick():
            nonlocal t, frame_index
            t += period
            sensors.feed(p, t)
            start = time.perf_counter()
            p.encode(frames[frame_index % len(frames)], t)
            frame_index += 1
            vision = (time.perf_counter() - start) * 1e3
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
