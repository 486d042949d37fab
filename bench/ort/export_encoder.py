#!/usr/bin/python3
"""The vision side of bench/runtime_bench.py's pipeline (the same weights: the same seed and
construction) exported to ONNX for ONNX Runtime, for `crossgait bench runtime`.

usage: export_encoder.py --config CONFIG_YAML --out DIR

Writes into DIR:
  encoder_fp32.onnx  kept patches (normalised, [1, n, 3 p p]) and their position embeddings
                     ([1, n, D]) -> the image keys/values of the cross-attention ([1, n + 1, 2 H d]):
                     patch embedding, cls token, the ViT blocks, the final norm, the K/V projection
                     (what the engine's and the PyTorch side's vision step compute after the crop);
  encoder_int8.onnx  the same with every weight MatMul rewritten as ONNX Runtime's dynamic
                     quantisation writes it (DynamicQuantizeLinear on the activations, MatMulInteger
                     with int8 weights quantised per output channel, Cast, Mul by the two scales, the
                     bias Add kept): ORT fuses it into DynamicQuantizeMatMul;
  patches.bin, pos.bin, reference.bin  float32 inputs and the PyTorch fp32 output on them;
  inputs.json        their shapes, and how many MatMuls were quantised.

ORT's own quantisation tool (onnxruntime.quantization) is a pip package that Debian does not
have; this rewrite uses Debian's python3-onnx.
"""
import argparse
import json
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
import runtime_bench  # noqa: E402

import onnx  # noqa: E402
from onnx import helper, numpy_helper, TensorProto  # noqa: E402


class VisionKV(nn.Module):
    """runtime_bench.Pipeline.encode after the crop, normalisation and masking."""

    def __init__(self, p):
        super().__init__()
        self.mae, self.patch, self.kv_proj = p.mae, p.patch, p.kv_proj

    def forward(self, patches, pos):
        mae = self.mae
        z = self.patch(patches) + pos
        z = torch.cat(((mae.cls_token + mae.pos_embed[:, :1, :]), z), dim=1)
        for blk in mae.blocks:
            z = blk(z)
        return self.kv_proj(mae.norm(z))


def quantise_weight_matmuls(model):
    """Every MatMul whose second input is a 2-D float initializer [K, N] becomes
    DynamicQuantizeLinear(x) -> MatMulInteger(xq, wq, x_zero, 0) -> Cast -> Mul(x_scale) -> Mul(w_scale)."""
    g = model.graph
    inits = {i.name: i for i in g.initializer}
    nodes, count = [], 0
    for node in g.node:
        w = inits.get(node.input[1]) if node.op_type == "MatMul" and len(node.input) == 2 else None
        if w is None or len(w.dims) != 2 or w.data_type != TensorProto.FLOAT:
            nodes.append(node)
            continue
        wf = numpy_helper.to_array(w).astype(np.float32)  # [K, N]
        scale = np.maximum(np.abs(wf).max(axis=0), 1e-12) / 127.0  # per output channel
        wq = np.clip(np.round(wf / scale), -127, 127).astype(np.int8)
        base = f"q{count}_"
        g.initializer.extend([numpy_helper.from_array(wq, base + "w"),
                              numpy_helper.from_array(scale.astype(np.float32), base + "w_scale"),
                              numpy_helper.from_array(np.zeros(wf.shape[1], np.int8), base + "w_zero")])
        x = node.input[0]
        nodes += [
            helper.make_node("DynamicQuantizeLinear", [x], [base + "xq", base + "x_scale", base + "x_zero"]),
            helper.make_node("MatMulInteger", [base + "xq", base + "w", base + "x_zero", base + "w_zero"], [base + "acc"]),
            helper.make_node("Cast", [base + "acc"], [base + "accf"], to=TensorProto.FLOAT),
            helper.make_node("Mul", [base + "accf", base + "x_scale"], [base + "xs"]),
            helper.make_node("Mul", [base + "xs", base + "w_scale"], [node.output[0]]),
        ]
        count += 1
    used = {i for n in nodes for i in n.input}
    keep = [i for i in g.initializer if i.name in used]
    del g.node[:]
    g.node.extend(nodes)
    del g.initializer[:]
    g.initializer.extend(keep)
    return count


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    with open(a.config) as f:
        c = yaml.safe_load(f)
    c["fusion"]["layer_norm_eps"] = float(c["fusion"]["layer_norm_eps"])
    torch.manual_seed(0)  # as runtime_bench.py: the same weights
    with torch.inference_mode():
        p = runtime_bench.Pipeline(c, "fp32")
    v = c["vision"]
    side = v["image_size"] // v["patch_size"]
    kept = side * side if v["mask_at_inference"] == "none" else int(side * side * (1 - float(v["mask_ratio"])))
    g = torch.Generator().manual_seed(7)
    patches = torch.randn(1, kept, 3 * v["patch_size"] ** 2, generator=g)
    pos = p.mae.pos_embed[:, 1:kept + 1, :].detach().clone()
    model = VisionKV(p).eval()
    with torch.no_grad():
        reference = model(patches, pos)
    os.makedirs(a.out, exist_ok=True)
    fp32 = os.path.join(a.out, "encoder_fp32.onnx")
    with torch.no_grad():
        torch.onnx.export(model, (patches, pos), fp32, input_names=["patches", "pos"], output_names=["kv"],
                          opset_version=17, do_constant_folding=True)
    m = onnx.load(fp32)
    quantised = quantise_weight_matmuls(m)
    onnx.checker.check_model(m)
    onnx.save(m, os.path.join(a.out, "encoder_int8.onnx"))
    for name, t in (("patches", patches), ("pos", pos), ("reference", reference)):
        t.numpy().astype(np.float32).tofile(os.path.join(a.out, name + ".bin"))
    with open(os.path.join(a.out, "inputs.json"), "w") as f:
        json.dump({"patches": list(patches.shape), "pos": list(pos.shape), "reference": list(reference.shape),
                   "quantised_matmuls": quantised}, f)
    print("exported", fp32, "and encoder_int8.onnx:", quantised, "weight MatMuls quantised")


if __name__ == "__main__":
    main()
