#!/usr/bin/python3
"""PyTorch reference for the parity tests: builds each network and loss in plain PyTorch,
following the reference implementations (facebookresearch/mae, Franceschi et al.'s causal CNN,
Khosla et al.'s SupCon, Bardes et al.'s VICReg), and saves weights, inputs, outputs and
gradients with torch.save: {'model': OrderedDict state_dict, 'io': OrderedDict of tensors}.

Written independently of the C++ code: attention goes through PyTorch's own
F.multi_head_attention_forward or an explicit per-head loop, causal convolutions through
symmetric padding and a chomp, as the reference code does.

usage: reference_modules.py {vit,cnn,fusion,losses,encode,check-ours} OUT.pt [options]
"""
import argparse
import collections
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

torch.set_num_threads(1)


# ---------------------------------------------------------------- MAE (models_mae.py) ----
def sincos_1d(dim, pos):
    omega = np.arange(dim // 2, dtype=np.float64) / (dim / 2.0)
    omega = 1.0 / 10000 ** omega
    out = np.einsum("m,d->md", pos.reshape(-1), omega)
    return np.concatenate([np.sin(out), np.cos(out)], axis=1)


def sincos_2d(dim, grid_size, cls_token):
    grid_h = np.arange(grid_size, dtype=np.float32)
    grid_w = np.arange(grid_size, dtype=np.float32)
    grid = np.stack(np.meshgrid(grid_w, grid_h), axis=0).reshape([2, 1, grid_size, grid_size])
    emb = np.concatenate([sincos_1d(dim // 2, grid[0]), sincos_1d(dim // 2, grid[1])], axis=1)
    if cls_token:
        emb = np.concatenate([np.zeros([1, dim]), emb], axis=0)
    return emb


class Attention(nn.Module):  # timm names; computed by PyTorch's own MHA kernel
    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, dim * 3)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        t = x.transpose(0, 1)  # [N, B, D]
        out, _ = F.multi_head_attention_forward(
            t, t, t, x.shape[-1], self.heads, self.qkv.weight, self.qkv.bias, None, None, False,
            0.0, self.proj.weight, self.proj.bias, training=False, need_weights=False)
        return out.transpose(0, 1)


class Mlp(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, dim, heads, mlp_ratio):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class PatchEmbed(nn.Module):
    def __init__(self, patch, dim):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, patch, patch)

    def forward(self, x):
        return self.proj(x).flatten(2).transpose(1, 2)


class MAE(nn.Module):
    def __init__(self, img, patch, dim, depth, heads, ddim, ddepth, dheads, mlp_ratio=4.0,
                 norm_pix_loss=False):
        super().__init__()
        self.patch = patch
        self.norm_pix_loss = norm_pix_loss
        grid = img // patch
        n = grid * grid
        self.patch_embed = PatchEmbed(patch, dim)
        self.cls_token = nn.Parameter(torch.randn(1, 1, dim) * 0.02)
        self.pos_embed = nn.Parameter(
            torch.from_numpy(sincos_2d(dim, grid, True)).float().unsqueeze(0), requires_grad=False)
        self.blocks = nn.ModuleList([Block(dim, heads, mlp_ratio) for _ in range(depth)])
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.decoder_embed = nn.Linear(dim, ddim)
        self.mask_token = nn.Parameter(torch.randn(1, 1, ddim) * 0.02)
        self.decoder_pos_embed = nn.Parameter(
            torch.from_numpy(sincos_2d(ddim, grid, True)).float().unsqueeze(0), requires_grad=False)
        self.decoder_blocks = nn.ModuleList([Block(ddim, dheads, mlp_ratio) for _ in range(ddepth)])
        self.decoder_norm = nn.LayerNorm(ddim, eps=1e-6)
        self.decoder_pred = nn.Linear(ddim, patch * patch * 3)
        with torch.no_grad():  # non-trivial norms so their gradients are tested too
            for m in self.modules():
                if isinstance(m, nn.LayerNorm):
                    m.weight.uniform_(0.5, 1.5)
                    m.bias.uniform_(-0.1, 0.1)

    def patchify(self, imgs):
        p = self.patch
        h = w = imgs.shape[2] // p
        x = imgs.reshape(imgs.shape[0], 3, h, p, w, p)
        x = torch.einsum("nchpwq->nhwpqc", x)
        return x.reshape(imgs.shape[0], h * w, p * p * 3)

    def random_masking(self, x, mask_ratio, noise):
        N, L, D = x.shape
        len_keep = int(L * (1 - mask_ratio))
        ids_shuffle = torch.argsort(noise, dim=1)
        ids_restore = torch.argsort(ids_shuffle, dim=1)
        ids_keep = ids_shuffle[:, :len_keep]
        x_masked = torch.gather(x, dim=1, index=ids_keep.unsqueeze(-1).repeat(1, 1, D))
        mask = torch.ones([N, L])
        mask[:, :len_keep] = 0
        mask = torch.gather(mask, dim=1, index=ids_restore)
        return x_masked, mask, ids_restore

    def forward_encoder(self, x, mask_ratio, noise):
        x = self.patch_embed(x)
        x = x + self.pos_embed[:, 1:, :]
        if mask_ratio > 0:
            x, mask, ids_restore = self.random_masking(x, mask_ratio, noise)
        else:  # all patches in patch order (our documented mask-0 behaviour)
            mask = torch.zeros(x.shape[:2])
            ids_restore = torch.arange(x.shape[1]).unsqueeze(0).repeat(x.shape[0], 1)
        cls = self.cls_token + self.pos_embed[:, :1, :]
        x = torch.cat((cls.expand(x.shape[0], -1, -1), x), dim=1)
        for blk in self.blocks:
            x = blk(x)
        return self.norm(x), mask, ids_restore

    def forward_decoder(self, x, ids_restore):
        x = self.decoder_embed(x)
        mask_tokens = self.mask_token.repeat(x.shape[0], ids_restore.shape[1] + 1 - x.shape[1], 1)
        x_ = torch.cat([x[:, 1:, :], mask_tokens], dim=1)
        x_ = torch.gather(x_, dim=1, index=ids_restore.unsqueeze(-1).repeat(1, 1, x.shape[2]))
        x = torch.cat([x[:, :1, :], x_], dim=1) + self.decoder_pos_embed
        for blk in self.decoder_blocks:
            x = blk(x)
        return self.decoder_pred(self.decoder_norm(x))[:, 1:, :]

    def forward_loss(self, imgs, pred, mask, norm_pix):
        target = self.patchify(imgs)
        if norm_pix:
            mean = target.mean(dim=-1, keepdim=True)
            var = target.var(dim=-1, keepdim=True)
            target = (target - mean) / (var + 1.0e-6) ** 0.5
        loss = ((pred - target) ** 2).mean(dim=-1)
        return (loss * mask).sum() / mask.sum()


def grads_into(io, module, prefix="grad."):
    for name, p in module.named_parameters():
        if p.requires_grad:
            io[prefix + name] = p.grad.detach().clone() if p.grad is not None else torch.zeros_like(p)


def save(out, model_state, io):
    torch.save({"model": model_state, "io": io}, out)


def make_vit(args):
    torch.manual_seed(args.seed)
    m = MAE(args.img, args.patch, args.dim, args.depth, args.heads, args.ddim, args.ddepth,
            args.dheads)
    m.eval()
    io = collections.OrderedDict()
    imgs = torch.randn(2, 3, args.img, args.img)
    L = (args.img // args.patch) ** 2
    noise = torch.rand(2, L)
    io["imgs"], io["noise"] = imgs, noise
    latent, mask, ids_restore = m.forward_encoder(imgs, 0.75, noise)
    pred = m.forward_decoder(latent, ids_restore)
    loss = m.forward_loss(imgs, pred, mask, norm_pix=False)
    loss.backward()
    io["latent"], io["mask"], io["ids_restore"] = latent.detach(), mask, ids_restore
    io["pred"], io["loss"] = pred.detach(), loss.detach()
    grads_into(io, m)
    m.zero_grad()
    latent2, mask2, ids2 = m.forward_encoder(imgs, 0.75, noise)
    loss_np = m.forward_loss(imgs, m.forward_decoder(latent2, ids2), mask2, norm_pix=True)
    loss_np.backward()
    io["loss_norm_pix"] = loss_np.detach()
    grads_into(io, m, "grad_norm_pix.")
    with torch.no_grad():
        io["latent_unmasked"] = m.forward_encoder(imgs, 0.0, noise)[0]
        io["patches"] = m.patchify(imgs)
        io["pos_embed_64_8"] = torch.from_numpy(sincos_2d(64, 8, True)).float()
    save(args.out, m.state_dict(), io)


# ------------------------------------------------- causal CNN (Franceschi et al. 2019) ----
class Chomp1d(nn.Module):
    def __init__(self, n):
        super().__init__()
        self.n = n

    def forward(self, x):
        return x[:, :, :-self.n]


class CausalBlock(nn.Module):
    def __init__(self, cin, cout, k, d, slope):
        super().__init__()
        pad = (k - 1) * d
        self.conv1 = nn.utils.weight_norm(nn.Conv1d(cin, cout, k, padding=pad, dilation=d))
        self.conv2 = nn.utils.weight_norm(nn.Conv1d(cout, cout, k, padding=pad, dilation=d))
        self.residual = nn.Conv1d(cin, cout, 1) if cin != cout else None
        self.chomp = Chomp1d(pad) if pad > 0 else nn.Identity()
        self.slope = slope

    def forward(self, x):
        y = F.leaky_relu(self.chomp(self.conv1(x)), self.slope)
        y = F.leaky_relu(self.chomp(self.conv2(y)), self.slope)
        return y + (x if self.residual is None else self.residual(x))


class CausalCNNEncoder(nn.Module):
    def __init__(self, cin, channels, depth, reduced, out, k, base, slope=0.01):
        super().__init__()
        blocks, d = [], 1
        for i in range(depth):
            blocks.append(CausalBlock(cin if i == 0 else channels, channels, k, d, slope))
            d *= base
        blocks.append(CausalBlock(channels, reduced, k, d, slope))
        self.blocks = nn.ModuleList(blocks)
        self.linear = nn.Linear(reduced, out)

    def forward(self, x):
        for b in self.blocks:
            x = b(x)
        return self.linear(F.adaptive_max_pool1d(x, 1).squeeze(2))


def franceschi_triplet(encoder, batch, train, s):
    """TripletLoss.forward of Franceschi et al. with the sample drawn outside."""
    B = batch.shape[0]
    L, A = int(s["positive_length"]), int(s["anchor_length"])
    rep = encoder(torch.cat([batch[j:j + 1, :, s["anchor_begin"][j]:s["anchor_begin"][j] + A]
                             for j in range(B)]))
    pos = encoder(torch.cat([batch[j:j + 1, :, s["positive_begin"][j]:s["positive_begin"][j] + L]
                             for j in range(B)]))
    size = rep.shape[1]
    loss = -torch.mean(F.logsigmoid(torch.bmm(rep.view(B, 1, size), pos.view(B, size, 1))))
    K = s["negative_series"].shape[0]
    for i in range(K):
        neg = encoder(torch.cat([
            train[s["negative_series"][i, j]:s["negative_series"][i, j] + 1][
                :, :, s["negative_begin"][i, j]:s["negative_begin"][i, j] + L] for j in range(B)]))
        loss = loss + (1.0 / K) * -torch.mean(
            F.logsigmoid(-torch.bmm(rep.view(B, 1, size), neg.view(B, size, 1))))
    return loss


def make_cnn(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    m = CausalCNNEncoder(6, 8, 3, 12, 10, 3, 2)
    io = collections.OrderedDict()
    T, B, M, K = 30, 3, 5, 4
    x = torch.randn(B, 6, T)
    io["x"] = x
    out = m(x)
    w = torch.randn_like(out)
    (out * w).sum().backward()
    io["out"], io["out_weights"] = out.detach(), w
    grads_into(io, m)
    m.zero_grad()
    train = torch.randn(M, 6, T)
    pl = int(rng.integers(1, T + 1))
    al = int(rng.integers(pl, T + 1))
    ab = rng.integers(0, T - al + 1, size=B)
    pb = ab + rng.integers(0, al - pl + 1, size=B)
    s = {"positive_length": pl, "anchor_length": al, "anchor_begin": ab, "positive_begin": pb,
         "negative_series": rng.integers(0, M, size=(K, B)),
         "negative_begin": rng.integers(0, T - pl + 1, size=(K, B))}
    loss = franceschi_triplet(m, x, train, s)
    loss.backward()
    io["train"], io["triplet_loss"] = train, loss.detach()
    for k, v in s.items():
        io["sample." + k] = torch.as_tensor(np.asarray(v), dtype=torch.int64)
    grads_into(io, m, "grad_triplet.")
    save(args.out, m.state_dict(), io)


# ------------------------------------------------------------------------------ fusion ----
class RefAttention(nn.Module):
    """Multi-head attention written out head by head, inner width heads * head_dim. batched: the
    same maths with all heads in one matmul, as an efficient eager implementation computes it
    (bench/modules_bench.py times that)."""

    def __init__(self, dq, dkv, heads, hd, batched=False):
        super().__init__()
        self.heads, self.hd, self.batched = heads, hd, batched
        self.q_proj = nn.Linear(dq, heads * hd)
        self.k_proj = nn.Linear(dkv, heads * hd)
        self.v_proj = nn.Linear(dkv, heads * hd)
        self.out_proj = nn.Linear(heads * hd, dq)

    def forward(self, x, kv):
        q, k, v = self.q_proj(x), self.k_proj(kv), self.v_proj(kv)
        if self.batched:
            b, n, m = x.shape[0], x.shape[1], kv.shape[1]
            q = q.view(b, n, self.heads, self.hd).transpose(1, 2)
            k = k.view(b, m, self.heads, self.hd).transpose(1, 2)
            v = v.view(b, m, self.heads, self.hd).transpose(1, 2)
            a = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(self.hd), -1) @ v
            return self.out_proj(a.transpose(1, 2).reshape(b, n, self.heads * self.hd))
        outs = []
        for h in range(self.heads):
            sl = slice(h * self.hd, (h + 1) * self.hd)
            a = torch.softmax(q[..., sl] @ k[..., sl].transpose(-1, -2) / math.sqrt(self.hd), -1)
            outs.append(a @ v[..., sl])
        return self.out_proj(torch.cat(outs, -1))


class RefBlock(nn.Module):
    def __init__(self, d, dkv, heads, hd, ffn, batched=False):
        super().__init__()
        self.attn = RefAttention(d, dkv, heads, hd, batched)
        self.norm1 = nn.LayerNorm(d)
        self.ffn1 = nn.Linear(d, ffn)
        self.ffn2 = nn.Linear(ffn, d)
        self.norm2 = nn.LayerNorm(d)

    def forward(self, x, kv):
        x = self.norm1(x + self.attn(x, kv))
        return self.norm2(x + self.ffn2(F.relu(self.ffn1(x))))


class RefFusion(nn.Module):
    def __init__(self, d, de, heads, hd, ffn, nsa, batched=False):
        super().__init__()
        self.cross = RefBlock(d, de, heads, hd, ffn, batched)
        self.self_blocks = nn.ModuleList([RefBlock(d, d, heads, hd, ffn, batched) for _ in range(nsa)])

    def forward(self, z_ts, z_img):
        x = self.cross(z_ts.unsqueeze(1), z_img)
        for b in self.self_blocks:
            x = b(x, x)
        return x.squeeze(1)


class RefMlpFusion(nn.Module):
    def __init__(self, d, de, hidden):
        super().__init__()
        self.fc1 = nn.Linear(d + de, hidden)
        self.fc2 = nn.Linear(hidden, d)

    def forward(self, z_ts, z_img):
        return self.fc2(F.relu(self.fc1(torch.cat([z_ts, z_img.mean(1)], 1))))


class RefTwoLayer(nn.Module):
    def __init__(self, din, hidden, dout):
        super().__init__()
        self.fc1 = nn.Linear(din, hidden)
        self.fc2 = nn.Linear(hidden, dout)

    def forward(self, x):
        return self.fc2(F.relu(self.fc1(x)))


class RefRegressor(nn.Module):
    def __init__(self, d, hidden):
        super().__init__()
        dims = [d] + hidden + [2]
        self.layers = nn.ModuleList([nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:])])

    def forward(self, x):
        for i, l in enumerate(self.layers):
            x = l(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


def make_fusion(args):
    torch.manual_seed(args.seed)
    d, de, B, N = 12, 20, 3, 7
    parts = collections.OrderedDict(
        fusion=RefFusion(d, de, 4, 5, 24, 2), mlp=RefMlpFusion(d, de, 16),
        head=RefTwoLayer(d, 10, 6), regressor=RefRegressor(d, [9, 7]))
    with torch.no_grad():
        for m in parts["fusion"].modules():
            if isinstance(m, nn.LayerNorm):
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.1, 0.1)
    io = collections.OrderedDict()
    z_ts = torch.randn(B, d, requires_grad=True)
    z_img = torch.randn(B, N, de, requires_grad=True)
    io["z_ts"], io["z_img"] = z_ts.detach().clone(), z_img.detach().clone()
    outs = {
        "fusion": parts["fusion"](z_ts, z_img), "mlp": parts["mlp"](z_ts, z_img),
        "head": parts["head"](z_ts), "regressor": parts["regressor"](z_ts)}
    total = 0
    for name, out in outs.items():
        w = torch.randn_like(out)
        io["out." + name], io["weights." + name] = out.detach(), w
        total = total + (out * w).sum()
    total.backward()
    io["grad.z_ts"], io["grad.z_img"] = z_ts.grad, z_img.grad
    state = collections.OrderedDict()
    for name, m in parts.items():
        grads_into(io, m, "grad." + name + ".")
        for k, v in m.state_dict().items():
            state[name + "." + k] = v
    save(args.out, state, io)


# ------------------------------------------------------------------------------ losses ----
def khosla_supcon(features, labels, tau, base_tau):
    """SupConLoss (contrast_mode 'all', one view) with anchors lacking positives excluded."""
    f = F.normalize(features, dim=1)
    n = f.shape[0]
    mask = torch.eq(labels.view(-1, 1), labels.view(1, -1)).float()
    logits = torch.div(f @ f.T, tau)
    logits_max, _ = torch.max(logits, dim=1, keepdim=True)
    logits = logits - logits_max.detach()
    logits_mask = torch.ones(n, n) - torch.eye(n)
    mask = mask * logits_mask
    exp_logits = torch.exp(logits) * logits_mask
    log_prob = logits - torch.log(exp_logits.sum(1, keepdim=True))
    keep = mask.sum(1) > 0
    mean_log_prob_pos = (mask * log_prob).sum(1)[keep] / mask.sum(1)[keep]
    return (-(tau / base_tau) * mean_log_prob_pos).mean()


def bardes_vicreg(x, y, sim=25.0, std_c=25.0, cov_c=1.0):
    n, d = x.shape
    repr_loss = F.mse_loss(x, y)
    x = x - x.mean(dim=0)
    y = y - y.mean(dim=0)
    std_x = torch.sqrt(x.var(dim=0) + 0.0001)
    std_y = torch.sqrt(y.var(dim=0) + 0.0001)
    std_loss = torch.mean(F.relu(1 - std_x)) / 2 + torch.mean(F.relu(1 - std_y)) / 2
    cov_x = (x.T @ x) / (n - 1)
    cov_y = (y.T @ y) / (n - 1)

    def off(m):
        return m.flatten()[:-1].view(d - 1, d + 1)[:, 1:].flatten()

    cov_loss = off(cov_x).pow_(2).sum().div(d) + off(cov_y).pow_(2).sum().div(d)
    return sim * repr_loss + std_c * std_loss + cov_c * cov_loss


def make_losses(args):
    torch.manual_seed(args.seed)
    io = collections.OrderedDict()
    feats = torch.randn(9, 6, requires_grad=True)
    labels = torch.tensor([0, 1, 0, 2, 1, 1, 0, 3, 2])  # class 3 has no positive
    loss = khosla_supcon(feats, labels, 0.05, 0.07)
    loss.backward()
    io["supcon.features"], io["supcon.labels"] = feats.detach().clone(), labels
    io["supcon.loss"], io["supcon.grad"] = loss.detach(), feats.grad
    x = (torch.randn(8, 5) * 0.5).requires_grad_(True)
    y = (x.detach() + 0.3 * torch.randn(8, 5)).requires_grad_(True)
    loss = bardes_vicreg(x, y)
    loss.backward()
    io["vicreg.x"], io["vicreg.y"] = x.detach().clone(), y.detach().clone()
    io["vicreg.loss"], io["vicreg.grad_x"], io["vicreg.grad_y"] = loss.detach(), x.grad, y.grad
    save(args.out, collections.OrderedDict(), io)


# ---------------------------------------------- `crossgait mae encode` end to end -------
def make_encode(args):
    """An encoder-only checkpoint in the public layout, an RGB image, the expected tokens."""
    torch.manual_seed(args.seed)
    m = MAE(args.img, args.patch, args.dim, args.depth, args.heads, 16, 1, 2)
    m.eval()
    encoder_only = collections.OrderedDict(
        (k, v) for k, v in m.state_dict().items()
        if not (k.startswith("decoder_") or k == "mask_token"))
    torch.save({"model": encoder_only}, args.out)
    rng = np.random.default_rng(args.seed)
    h, w = args.img + 9, args.img + 14
    image = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    np.save(args.out + ".image.npy", image)
    top, left = h - args.img, (w - args.img) // 2
    crop = torch.from_numpy(image[top:, left:left + args.img].copy()).permute(2, 0, 1).float() / 255
    mean = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1)
    x = ((crop - mean) / std).unsqueeze(0)
    L = (args.img // args.patch) ** 2
    torch.manual_seed(args.mask_seed)
    noise = torch.rand(1, L)
    with torch.no_grad():
        tokens = m.forward_encoder(x, args.mask_ratio, noise)[0][0]
    np.save(args.out + ".tokens.npy", tokens.numpy())


def check_ours(args):
    """Loads weights that crossgait wrote (strictly, into the reference MAE) and encodes the
    images it wrote: proves our files have the public layout."""
    m = MAE(args.img, args.patch, args.dim, args.depth, args.heads, args.ddim, args.ddepth,
            args.dheads)
    ckpt = torch.load(args.out)
    assert isinstance(ckpt["model"], collections.OrderedDict), type(ckpt["model"])
    m.load_state_dict(ckpt["model"], strict=True)
    m.eval()
    io = torch.load(args.out + ".io")["io"]
    with torch.no_grad():
        latent = m.forward_encoder(io["imgs"], 0.75, io["noise"])[0]
        pred = m.forward_decoder(latent, m.forward_encoder(io["imgs"], 0.75, io["noise"])[2])
    np.save(args.out + ".latent.npy", latent.numpy())
    np.save(args.out + ".pred.npy", pred.numpy())


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["vit", "cnn", "fusion", "losses", "encode", "check-ours"])
    p.add_argument("out")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--img", type=int, default=32)
    p.add_argument("--patch", type=int, default=8)
    p.add_argument("--dim", type=int, default=32)
    p.add_argument("--depth", type=int, default=2)
    p.add_argument("--heads", type=int, default=4)
    p.add_argument("--ddim", type=int, default=16)
    p.add_argument("--ddepth", type=int, default=1)
    p.add_argument("--dheads", type=int, default=2)
    p.add_argument("--mask-ratio", type=float, default=0.75)
    p.add_argument("--mask-seed", type=int, default=0)
    a = p.parse_args()
    {"vit": make_vit, "cnn": make_cnn, "fusion": make_fusion, "losses": make_losses,
     "encode": make_encode, "check-ours": check_ours}[a.what](a)
