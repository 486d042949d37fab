#!/usr/bin/python3
"""The modules of bench/modules_bench.cpp in PyTorch eager, same sizes, batch 1, fp32,
inference: median of 5 repetitions of timed loops, in milliseconds.

usage: modules_bench.py CROSSGAIT_BINARY   (reads the presets through `crossgait config show`)
"""
import os
import statistics
import subprocess
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "crossgait", "models"))
import reference_modules as ref  # noqa: E402


def Fusion(d, de, f):
    """The cross-attention fusion with all heads in one matmul, as an efficient eager
    implementation would compute it (reference_modules.RefFusion, batched)."""
    return ref.RefFusion(d, de, f["num_heads"], f["head_dim"], f["ffn_dim"], f["num_self_attention"],
                         batched=True)


class LeftPaddedCNN(nn.Module):
    """The causal CNN as our C++ computes it: weight norm per call, left padding only (the
    reference pads both sides and chomps, twice the work on the dilated blocks)."""

    def __init__(self, ref_cnn):
        super().__init__()
        self.ref = ref_cnn

    def forward(self, x):
        for b in self.ref.blocks:
            y = x
            for conv in (b.conv1, b.conv2):
                d, k = conv.dilation[0], conv.kernel_size[0]
                w = torch._weight_norm(conv.weight_v, conv.weight_g, 0)
                y = F.leaky_relu(F.conv1d(F.pad(y, ((k - 1) * d, 0)), w, conv.bias, dilation=d),
                                 b.slope)
            x = y + (x if b.residual is None else b.residual(x))
        return self.ref.linear(torch.amax(x, 2))


def median_ms(fn, min_time=0.2, reps=5):
    for _ in range(3):
        fn()
    results = []
    for _ in range(reps):
        n, start = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        results.append(elapsed / n * 1e3)
    return statistics.median(results)


def main():
    binary = sys.argv[1]
    for preset in ["paper", "small"]:
        c = yaml.safe_load(subprocess.check_output([binary, "config", "show", "--preset", preset]))
        v, t, f, r = c["vision"], c["ts"], c["fusion"], c["regressor"]
        torch.manual_seed(0)
        mae = ref.MAE(v["image_size"], v["patch_size"], v["embed_dim"], v["depth"], v["num_heads"],
                      v["decoder_embed_dim"], 1, v["decoder_num_heads"], v["mlp_ratio"]).eval()
        cnn = ref.CausalCNNEncoder(t["input_channels"], t["channels"], t["depth"],
                                   t["reduced_size"], t["out_dim"], t["kernel_size"],
                                   t["dilation_base"], t["leaky_relu_slope"]).eval()
        left_cnn = LeftPaddedCNN(cnn).eval()
        with torch.no_grad():
            xx = torch.randn(1, t["input_channels"], t["window"])
            assert torch.allclose(left_cnn(xx), cnn(xx), atol=1e-5)
        d, de = t["out_dim"], v["embed_dim"]
        fusion = Fusion(d, de, f).eval()
        mlp = ref.RefMlpFusion(d, de, f["mlp_hidden"]).eval()
        reg = ref.RefRegressor(d, r["hidden"]).eval()
        L = (v["image_size"] // v["patch_size"]) ** 2
        tokens = 1 + int(L * (1 - v["mask_ratio"]))
        img = torch.randn(1, 3, v["image_size"], v["image_size"])
        noise = torch.rand(1, L)
        x = torch.randn(1, t["input_channels"], t["window"])
        z_ts, z_img = torch.randn(1, d), torch.randn(1, tokens, de)
        cases = [
            ("VisionEncoder/masked", lambda: mae.forward_encoder(img, v["mask_ratio"], noise)),
            ("VisionEncoder/unmasked", lambda: mae.forward_encoder(img, 0.0, noise)),
            ("TimeSeriesEncoder", lambda: left_cnn(x)),
            ("TimeSeriesEncoder/franceschi_padding", lambda: cnn(x)),
            ("CrossAttentionFusion", lambda: fusion(z_ts, z_img)),
            ("MlpFusion", lambda: mlp(z_ts, z_img)),
            ("Regressor", lambda: reg(z_ts)),
        ]
        for threads in [1, 2]:
            torch.set_num_threads(threads)
            with torch.no_grad():
                for name, fn in cases:
                    print(f"{name}\t{preset}\t{threads}\t{median_ms(fn):.4f}", flush=True)


if __name__ == "__main__":
    main()
