"""Python side of state_dict_io_test.cpp: writes checkpoints with torch.save, checks ours.

  make OUT_DIR             checkpoints, raw pickles and the ground truth the C++ test reads
  check FILE ENTRY MANIFEST loads a C++-written FILE with torch.load and compares it with the raw
                           bytes listed in MANIFEST; exits non-zero on any difference

Ground truth is independent of any pickle reader: each tensor's bytes, made contiguous, in its
own file, listed in a manifest (name, dtype, shape, file), one tab-separated line per tensor.
"""

import argparse
import collections
import os
import pickle
import sys
import zipfile

import numpy
import torch
from torch import nn


class Net(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(4, 3)
        self.bn = nn.BatchNorm1d(3)  # float buffers plus an int64 num_batches_tracked
        self.seq = nn.Sequential(nn.Linear(3, 2), nn.ReLU(), nn.Linear(2, 2, bias=False))
        self.register_buffer("half_buf", torch.randn(2, 3).half())
        self.register_buffer("steps", torch.arange(5, dtype=torch.int64) * 3_000_000_000)

    def forward(self, x):
        return self.seq(self.bn(self.fc(x)))


class Order(nn.Module):
    """Mirrors the C++ module of ModuleStateDictOrderMatchesPython."""

    def __init__(self):
        super().__init__()
        self.register_buffer("scale", torch.ones(1))
        self.body = nn.Sequential(nn.Linear(3, 4), nn.ReLU(), nn.Linear(4, 2))
        self.head = nn.Linear(2, 1)
        self.gain = nn.Parameter(torch.ones(2))


def raw_bytes(t):
    flat = t.detach().clone().contiguous().reshape(-1)
    return flat.view(torch.uint8).numpy().tobytes() if flat.numel() else b""


def dtype_name(t):
    return str(t.dtype).replace("torch.", "")


def flatten(d, prefix=""):
    for k, v in d.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            yield from flatten(v, name)
        else:
            yield name, v


def write_truth(out_dir, stem, state_dict):
    os.makedirs(os.path.join(out_dir, stem), exist_ok=True)
    with open(os.path.join(out_dir, stem + ".tsv"), "w") as manifest:
        for i, (name, t) in enumerate(flatten(state_dict)):
            path = os.path.join(out_dir, stem, f"{i}.bin")
            with open(path, "wb") as f:
                f.write(raw_bytes(t))
            shape = ",".join(str(s) for s in t.shape)
            manifest.write(f"{name}\t{dtype_name(t)}\t{shape}\t{path}\n")


def rewrite_zip(src, dst, edit):
    """Copies a zip archive record by record; edit(name, data) returns new data or None."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for info in zin.infolist():
            data = edit(info.filename, zin.read(info.filename))
            if data is not None:
                zout.writestr(info.filename, data)


def make(out_dir):
    torch.manual_seed(0)
    net = Net()
    net.train()
    optimizer = torch.optim.SGD(net.parameters(), lr=0.1, momentum=0.9)
    net(torch.randn(8, 4)).sum().backward()  # moves the BatchNorm statistics
    optimizer.step()

    sd = net.state_dict()
    assert isinstance(sd, collections.OrderedDict)
    sd["shared.t"] = sd["fc.weight"].t()  # transposed view of fc.weight's storage
    sd["shared.t_again"] = sd["shared.t"]  # the same tensor object twice (memo)
    sd["shared.row"] = sd["fc.weight"][1]  # a view at a storage offset
    sd["noncontig"] = torch.randn(4, 6)[:, 1::2]
    sd["expanded"] = torch.randn(3, 1).expand(3, 4)  # stride 0
    sd["bf16"] = torch.randn(5).bfloat16()
    sd["f64"] = torch.randn(2, 2, dtype=torch.float64)
    sd["flags"] = torch.tensor([True, False, True])
    sd["i32"] = torch.tensor([1, -2, 2**31 - 1], dtype=torch.int32)
    sd["u8"] = torch.tensor([0, 255, 7], dtype=torch.uint8)
    sd["scalar"] = torch.tensor(3.5)
    sd["empty"] = torch.zeros(0, 3)
    sd["nested"] = {"a": torch.randn(2), "b": {"c": torch.arange(3)}}
    checkpoint = {
        "model": sd,
        "epoch": 7,
        "args": argparse.Namespace(lr=0.1, preset="small"),
        "np_scalar": numpy.float64(1.5),
        "optimizer": optimizer.state_dict(),
    }
    write_truth(out_dir, "truth", sd)
    for protocol in (2, 4, 5):
        name = "model.pt" if protocol == 2 else f"model_p{protocol}.pt"
        torch.save(checkpoint, os.path.join(out_dir, name), pickle_protocol=protocol)

    # A bare dict of nn.Parameter objects (pickled through _rebuild_parameter).
    params = collections.OrderedDict(net.named_parameters())
    torch.save(params, os.path.join(out_dir, "params.pt"))
    write_truth(out_dir, "params", params)

    torch.save(checkpoint, os.path.join(out_dir, "legacy.pt"), _use_new_zipfile_serialization=False)
    model_pt = os.path.join(out_dir, "model.pt")
    rewrite_zip(model_pt, os.path.join(out_dir, "missing_record.pt"),
                lambda n, d: None if n.endswith("/data/0") else d)
    rewrite_zip(model_pt, os.path.join(out_dir, "short_record.pt"),
                lambda n, d: d[: len(d) // 2] if n.endswith("/data/0") else d)
    rewrite_zip(model_pt, os.path.join(out_dir, "bad_pickle.pt"),
                lambda n, d: d[: len(d) // 2] if n.endswith("/data.pkl") else d)

    # Plain pickles exercising the opcodes torch.save does not use, at every protocol.
    shared = [1, 2]
    misc = collections.OrderedDict([
        ("int_small", 5), ("int_neg", -70000), ("int_big", 2**40), ("int_huge", 2**70),
        ("float", 0.1), ("none", None), ("true", True), ("false", False),
        ("str", "h\u00e9llo \u2713"), ("long_str", "x" * 300), ("bytes", b"\x00\xff\x10"),
        ("list", [1, [2, 3], ()]), ("tuple", (1, "a", 2.5)), ("set", {3}),
        (7, "int key"), ((1, 2), "tuple key"),
        ("ns", argparse.Namespace(a=1)),
        ("od", collections.OrderedDict([("b", 2), ("a", 1)])),
        ("many", [f"s{i}" for i in range(300)]),
        ("shared", shared), ("shared_again", shared),
    ])
    for protocol in (2, 3, 4, 5):
        with open(os.path.join(out_dir, f"misc_p{protocol}.pkl"), "wb") as f:
            pickle.dump(misc, f, protocol=protocol)

    order = Order()
    with open(os.path.join(out_dir, "order.txt"), "w") as f:
        for name, t in order.state_dict().items():
            f.write(f"{name}\t{','.join(str(s) for s in t.shape)}\n")


def check(path, entry, manifest):
    failures = []
    with zipfile.ZipFile(path) as z:
        print("records:", " ".join(z.namelist()))
    # weights_only: the restricted unpickler that torch >= 2.6 uses by default must accept it.
    try:
        obj = torch.load(path, weights_only=True)
    except TypeError:  # torch < 1.13 has no weights_only
        obj = torch.load(path)
    if entry:
        if type(obj) is not dict or list(obj.keys()) != [entry]:
            failures.append(f"top level is {type(obj).__name__} with keys {list(obj)}")
        sd = obj.get(entry)
    else:
        sd = obj
    if type(sd) is not collections.OrderedDict:
        failures.append(f"state dict is a {type(sd).__name__}, not a collections.OrderedDict")
    expected = []
    with open(manifest) as f:
        for line in f:
            name, dtype, shape, raw = line.rstrip("\n").split("\t")
            expected.append((name, dtype, tuple(int(s) for s in shape.split(",") if s), raw))
    if list(sd.keys()) != [e[0] for e in expected]:
        failures.append(f"keys {list(sd.keys())} != {[e[0] for e in expected]}")
    for name, dtype, shape, raw in expected:
        t = sd.get(name)
        if not isinstance(t, torch.Tensor):
            failures.append(f"{name}: not a tensor")
            continue
        with open(raw, "rb") as f:
            want = f.read()
        if dtype_name(t) != dtype or tuple(t.shape) != shape or raw_bytes(t) != want:
            failures.append(f"{name}: {dtype_name(t)} {tuple(t.shape)} differs from "
                            f"{dtype} {shape} or in its bytes")
        if t.requires_grad:
            failures.append(f"{name}: requires_grad")
    if failures:
        print("\n".join(failures))
        sys.exit(1)
    print("OK", len(expected), "tensors")


def main():
    command = sys.argv[1]
    if command == "make":
        make(sys.argv[2])
    elif command == "check":
        check(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        sys.exit(f"unknown command {command}")


if __name__ == "__main__":
    main()
