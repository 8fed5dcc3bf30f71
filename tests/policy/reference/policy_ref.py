#!/usr/bin/python3
"""PyTorch reference of the Sieve policy (policy/policy.h), written independently of the C++.

Run with Debian's interpreter, which sees python3-torch:  /usr/bin/python3 policy_ref.py
It builds five tiny models (FiLM head, concatenation head, FiLM head with stage II's residual
branch, with its preference-only gain, and with that gain reading the raw preference too)
with random weights, runs a
batch that prunes at keep < 1 with recorded noise seeds, and writes golden.bin: weights,
inputs, outputs (mean, mu, z, kept indices, scores), the loss, every parameter gradient,
and a 10-step AdamW (+ grad clipping) loss trajectory, all in float64. The C++ test
tests/policy/reference_test.cc loads the same weights and must agree.

The module is also imported by scripts/bench_model_torch.py (same architecture, float32).

golden.bin layout (readable by common/binio.h's BinaryReader):
  8-byte magic "SIEVEGLD" | u32 version 1 | u32 count | count x tensor | u32 CRC-32
  tensor = u32 name length | name | u32 ndim | ndim x i64 dims | u64 numel | numel x f64
"""
import math
import os
import struct
import sys
import zlib

import torch
import torch.nn.functional as F

M64 = (1 << 64) - 1


def splitmix64(x):
    x = (x + 0x9E3779B97F4A7C15) & M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & M64
    return x ^ (x >> 31)


def counter_uniform(seed, i):
    h = splitmix64(splitmix64(seed) ^ i)
    return (h >> 11) * (1.0 / 9007199254740992.0)


def param_specs(c):
    """(name, shape, weight-decay) for every parameter, as the C++ PolicyT declares them."""
    D, E = c["d_model"], c["pref_embed"]
    np_ = (c["image_size"] // c["patch_size"]) ** 2
    pd = c["patch_size"] ** 2 * 3
    A = c["chunk"] * c["action_dim"]
    Z = c["chunk"] * D
    s = []

    def lin(n, i, o):
        s.append((n + ".w", (o, i), True))
        s.append((n + ".b", (o,), False))

    def ln(n):
        s.append((n + ".g", (D,), False))
        s.append((n + ".b", (D,), False))

    lin("vis.patch", pd, D)
    s.append(("vis.pos", (np_, D), False))
    s.append(("vis.view", (c["num_views"], D), False))
    s.append(("instr.tok", (c["vocab_size"], D), False))
    s.append(("instr.pos", (max(1, c["max_instr_len"]), D), False))
    s.append(("seq.bos", (D,), False))
    lin("seq.state", c["state_dim"], D)
    s.append(("seq.query", (c["chunk"], D), False))
    s.append(("prune.wq", (c["prune_dim"], D), True))
    s.append(("prune.wk", (c["prune_dim"], D), True))
    s.append(("prune.gate.w", (D,), False))
    s.append(("prune.gate.b", (1,), False))
    for l in range(c["num_layers"]):
        n = "blocks.%d" % l
        ln(n + ".ln1")
        lin(n + ".attn.qkv", D, 3 * D)
        lin(n + ".attn.proj", D, D)
        ln(n + ".ln2")
        lin(n + ".mlp.fc", D, c["mlp_ratio"] * D)
        lin(n + ".mlp.proj", c["mlp_ratio"] * D, D)
    ln("lnf")
    lin("head.pref.fc1", c["pref_dim"], E)
    lin("head.pref.fc2", E, E)
    film = c["head"] == 0
    lin("head.fc0", Z + (0 if film else E), c["head_hidden1"])
    lin("head.fc1", c["head_hidden1"], c["head_hidden2"])
    lin("head.out", c["head_hidden2"], A)
    if film:
        lin("head.film0", E, 2 * c["head_hidden1"])
        lin("head.film1", E, 2 * c["head_hidden2"])
    s.append(("head.log_std", (A,), False))
    R = c.get("residual_hidden", 0)
    if R > 0:  # the residual branch, declared after every other parameter
        if c.get("residual_linear", 0):  # no hidden layer: res1 reads the raw preference
            lin("head.res1", c["pref_dim"], A)
        else:
            lin("head.res0", (0 if c.get("residual_gain", 0) else Z) + E + (c["pref_dim"] if c.get("residual_raw_w", 0) else 0)
                + (c["vocab_size"] if c.get("residual_task", 0) else 0), R)
            lin("head.res1", R, A)
        if c.get("residual_task_offset", 0):  # the task's offset: a map of the bag, no bias
            s.append(("head.res_task.w", (A, c["vocab_size"]), True))
        if c.get("residual_task_slope", 0):  # the task's scale of res1's weighted sum, likewise
            s.append(("head.res_slope.w", (A, c["vocab_size"]), True))
    return s


def resolve_k(pc, n):
    if pc["k"] >= 0:
        return min(max(pc["k"], 1), n)
    return min(max(int(math.floor(pc["keep_ratio"] * n + 1e-9)), 1), n)


def patches_of(img, c):
    """img (V, S, S, 3) float in [0, 255] -> (V * Np, P * P * 3) in [-1, 1], C++ order."""
    V, S, P = c["num_views"], c["image_size"], c["patch_size"]
    pps = S // P
    x = img.reshape(V, pps, P, pps, P, 3).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(V * pps * pps, P * P * 3) / 255.0 * 2.0 - 1.0


def layer_norm(x, P, n):
    return F.layer_norm(x, (x.shape[-1],), P[n + ".g"], P[n + ".b"], eps=1e-5)


def linear(x, P, n):
    return F.linear(x, P[n + ".w"], P[n + ".b"])


def block(x, P, l, c):
    n = "blocks.%d" % l
    D, NH = c["d_model"], c["num_heads"]
    dh = D // NH
    t = x.shape[0]
    h = layer_norm(x, P, n + ".ln1")
    qkv = linear(h, P, n + ".attn.qkv")
    q, k, v = qkv.split(D, dim=-1)
    q = q.reshape(t, NH, dh).transpose(0, 1)
    k = k.reshape(t, NH, dh).transpose(0, 1)
    v = v.reshape(t, NH, dh).transpose(0, 1)
    att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(dh), dim=-1)
    y = (att @ v).transpose(0, 1).reshape(t, D)
    x = x + linear(y, P, n + ".attn.proj")
    h = layer_norm(x, P, n + ".ln2")
    h = F.gelu(linear(h, P, n + ".mlp.fc"), approximate="tanh")
    return x + linear(h, P, n + ".mlp.proj"), att


def instruction_bags(tokens, c):
    """tokens [list per sample] -> (B, vocab_size): 1 where an id occurs in the first max_instr_len."""
    bags = torch.zeros(len(tokens), c["vocab_size"])
    for b, ids in enumerate(tokens):
        for i in ids[: c["max_instr_len"]]:
            bags[b, i] = 1.0
    return bags


def head(z, w, P, c, bags=None):
    """z (B, H*d), w (B, K), bags (B, vocab_size) for a branch that reads them -> mu (B, H*A)."""
    e = linear(torch.relu(linear(w, P, "head.pref.fc1")), P, "head.pref.fc2")
    film = c["head"] == 0
    d1, d2 = c["head_hidden1"], c["head_hidden2"]
    if film:
        h0 = linear(z, P, "head.fc0")
        f0 = linear(e, P, "head.film0")
        r0 = torch.relu((1 + f0[:, :d1]) * h0 + f0[:, d1:])
        h1 = linear(r0, P, "head.fc1")
        f1 = linear(e, P, "head.film1")
        r1 = torch.relu((1 + f1[:, :d2]) * h1 + f1[:, d2:])
    else:
        r0 = torch.relu(linear(torch.cat([z, e], dim=1), P, "head.fc0"))
        r1 = torch.relu(linear(r0, P, "head.fc1"))
    mu = linear(r1, P, "head.out")
    if c.get("residual_hidden", 0) > 0:  # mu + scale * tanh(res1(relu(res0([z, e]))))
        rin = e if c.get("residual_gain", 0) else torch.cat([z, e], dim=1)
        if c.get("residual_raw_w", 0):  # the raw preference after e: an input, no gradient
            rin = torch.cat([rin, w], dim=1)
        if c.get("residual_task", 0):  # the instruction's bag of token ids last: an input too
            rin = torch.cat([rin, bags.to(rin.dtype)], dim=1)
        h = w if c.get("residual_linear", 0) else torch.relu(linear(rin, P, "head.res0"))
        if c.get("residual_task_slope", 0) and c.get("residual_linear", 0):  # res1.w w + w_eff slope(t) + res1.b
            pre = F.linear(h, P["head.res1.w"]) + w[:, :1] * F.linear(bags.to(h.dtype), P["head.res_slope.w"]) + P["head.res1.b"]
        elif c.get("residual_task_slope", 0):  # (1 + slope(t)) * (res1.w h) + res1.b
            pre = F.linear(h, P["head.res1.w"]) * (1 + F.linear(bags.to(h.dtype), P["head.res_slope.w"])) + P["head.res1.b"]
        else:
            pre = linear(h, P, "head.res1")
        if c.get("residual_task_offset", 0):  # + the task's offset, before the tanh
            pre = pre + F.linear(bags.to(pre.dtype), P["head.res_task.w"])
        r = torch.tanh(pre)
        mu = mu * (1 + c["residual_scale"] * r) if c.get("residual_gain", 0) else mu + c["residual_scale"] * r
    return mu


def forward(P, c, batch):
    """batch: images (B, V, S, S, 3) float 0..255, tokens [list], state (B, sd), pref (B, K),
    prune [dict]. Returns mean, mu, z, kept, scores."""
    D, H = c["d_model"], c["chunk"]
    Np = (c["image_size"] // c["patch_size"]) ** 2
    zs, kept_all, scores_all = [], [], []
    for b in range(batch["images"].shape[0]):
        pc = batch["prune"][b]
        patches = patches_of(batch["images"][b], c)
        N = patches.shape[0]
        n_idx = torch.arange(N)
        vis = linear(patches, P, "vis.patch") + P["vis.pos"][n_idx % Np] + P["vis.view"][n_idx // Np]
        ids = batch["tokens"][b][: c["max_instr_len"]]
        L = len(ids)
        instr = P["instr.tok"][torch.tensor(ids, dtype=torch.long)] + P["instr.pos"][:L]
        # PARL-VLA scoring, Eq. 7-9
        kk = F.normalize(vis @ P["prune.wk"].T, dim=-1, eps=1e-12)
        if L > 0:
            q = F.normalize(instr @ P["prune.wq"].T, dim=-1, eps=1e-12)
            g = torch.sigmoid(instr @ P["prune.gate.w"] + P["prune.gate.b"])
            qbar = (g[:, None] * q).sum(0) / (g.sum() + 1e-6)
        else:
            qbar = torch.zeros(c["prune_dim"])
        s = kk @ qbar
        noise = torch.zeros(N)
        if pc["noise"] and pc["sigma"] > 0:
            noise = torch.tensor([pc["sigma"] * (counter_uniform(pc["seed"], n) - 0.5) for n in range(N)])
        sn = s + noise
        k = resolve_k(pc, N)
        vals = sn.detach().tolist()
        kept = sorted(sorted(range(N), key=lambda i: (-vals[i], i))[:k])
        m_soft = k * torch.softmax(sn / c["prune_tau"], dim=0)
        m = 1.0 + (m_soft - m_soft.detach())  # exactly 1 forward, softmax gradient backward
        kt = torch.tensor(kept, dtype=torch.long)
        st = linear(batch["state"][b][None], P, "seq.state")
        x = torch.cat([P["seq.bos"][None], m[kt][:, None] * vis[kt], instr, st,
                       P["seq.query"]], dim=0)
        for l in range(c["num_layers"]):
            x, _ = block(x, P, l, c)
        z = layer_norm(x[-H:], P, "lnf").reshape(-1)
        zs.append(z)
        kept_all.append(kept)
        scores_all.append(s)
    z = torch.stack(zs)
    mu = head(z, batch["pref"], P, c, instruction_bags(batch["tokens"], c))
    return torch.tanh(mu), mu, z, kept_all, torch.stack(scores_all)


def test_loss(mean, mu, z, log_std, target, u):
    """mse(mean, target) + 0.1 * mean NLL of pre-tanh samples u + 0.01 * mean(z^2)."""
    mse = ((mean - target) ** 2).mean()
    s = log_std.exp()
    a = torch.tanh(u)
    lp = (-0.5 * ((u - mu) / s) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
          - torch.log(1 - a * a + 1e-6)).sum(1)
    return mse - 0.1 * lp.mean() + 0.01 * (z ** 2).mean()


def decay_of(name):
    return (name.endswith(".w") and name != "prune.gate.w") or name in ("prune.wq", "prune.wk")


TINY = dict(image_size=16, patch_size=8, num_views=2, d_model=12, num_layers=2, num_heads=2,
            mlp_ratio=2, vocab_size=12, max_instr_len=6, state_dim=4, action_dim=4, chunk=2,
            pref_dim=2, prune_dim=6, prune_tau=0.5, head=0, pref_embed=8, head_hidden1=16,
            head_hidden2=12, log_std_init=-1.0, fastv_layer=1)
TRAJ = dict(steps=10, lr=1e-2, weight_decay=0.1, clip=1.0)


def make_case(c, seed):
    g = torch.Generator().manual_seed(seed)
    P = {}
    for name, shape, _ in param_specs(c):
        t = 0.3 * torch.randn(shape, generator=g)
        if name.endswith(".g"):
            t = 1.0 + 0.1 * torch.randn(shape, generator=g)
        if name == "head.log_std":
            t = -0.5 + 0.1 * torch.randn(shape, generator=g)
        P[name] = t.requires_grad_(True)
    B, V, S = 3, c["num_views"], c["image_size"]
    images = torch.randint(0, 256, (B, V, S, S, 3), generator=g).double()
    tokens = [[int(v) for v in torch.randint(0, c["vocab_size"], (L,), generator=g)] for L in (3, 5, 1)]
    # state and preference are float32 in the C++ PolicyBatch: use float32-representable values
    batch = dict(images=images, tokens=tokens,
                 state=torch.randn(B, c["state_dim"], generator=g).float().double(),
                 pref=torch.tensor([[1.0, 0.0], [0.3, 0.7], [0.5, 0.5]]).float().double(),
                 prune=[dict(keep_ratio=1.0, k=-1, noise=False, sigma=0.0, seed=0),
                        dict(keep_ratio=0.5, k=-1, noise=True, sigma=0.2, seed=7),
                        dict(keep_ratio=1.0, k=3, noise=True, sigma=0.5, seed=9)])
    A = c["chunk"] * c["action_dim"]
    target = 0.9 * torch.tanh(torch.randn(B, A, generator=g))
    u = torch.randn(B, A, generator=g)
    return P, batch, target, u


def run_case(prefix, c, seed, out):
    P, batch, target, u = make_case(c, seed)
    for k, v in c.items():
        out[prefix + "cfg." + k] = torch.tensor([float(v)])
    for name, _, _ in param_specs(c):
        out[prefix + "param." + name] = P[name].detach().clone()
    out[prefix + "in.images"] = batch["images"]
    for b, t in enumerate(batch["tokens"]):
        out[prefix + "in.tokens.%d" % b] = torch.tensor([float(x) for x in t])
    out[prefix + "in.state"] = batch["state"]
    out[prefix + "in.pref"] = batch["pref"]
    out[prefix + "in.prune"] = torch.tensor([[p["keep_ratio"], p["k"], float(p["noise"]), p["sigma"], p["seed"]]
                                             for p in batch["prune"]])
    out[prefix + "in.target"] = target
    out[prefix + "in.u"] = u
    mean, mu, z, kept, scores = forward(P, c, batch)
    loss = test_loss(mean, mu, z, P["head.log_std"], target, u)
    loss.backward()
    out[prefix + "out.mean"] = mean.detach()
    out[prefix + "out.mu"] = mu.detach()
    out[prefix + "out.z"] = z.detach()
    out[prefix + "out.scores"] = scores.detach()
    for b, kk in enumerate(kept):
        out[prefix + "out.kept.%d" % b] = torch.tensor([float(x) for x in kk])
    out[prefix + "loss"] = torch.tensor([loss.item()])
    for name, _, _ in param_specs(c):
        out[prefix + "grad." + name] = P[name].grad.detach().clone()
    # 10-step AdamW trajectory with gradient clipping, from the same weights
    P2 = {n: out[prefix + "param." + n].clone().requires_grad_(True) for n, _, _ in param_specs(c)}
    names = [n for n, _, _ in param_specs(c)]
    opt = torch.optim.AdamW([{"params": [P2[n] for n in names if decay_of(n)], "weight_decay": TRAJ["weight_decay"]},
                             {"params": [P2[n] for n in names if not decay_of(n)], "weight_decay": 0.0}],
                            lr=TRAJ["lr"], betas=(0.9, 0.999), eps=1e-8)
    losses, norms = [], []
    for _ in range(TRAJ["steps"]):
        opt.zero_grad()
        mean, mu, z, _, _ = forward(P2, c, batch)
        l = test_loss(mean, mu, z, P2["head.log_std"], target, u)
        l.backward()
        norms.append(float(torch.nn.utils.clip_grad_norm_([P2[n] for n in names], TRAJ["clip"])))
        opt.step()
        losses.append(l.item())
    out[prefix + "traj.loss"] = torch.tensor(losses)
    out[prefix + "traj.grad_norm"] = torch.tensor(norms)
    for n in names:
        out[prefix + "traj.final." + n] = P2[n].detach().clone()


def write_golden(path, tensors):
    body = bytearray(b"SIEVEGLD") + struct.pack("<I", 1) + struct.pack("<I", len(tensors))
    for name, t in tensors.items():
        t = t.detach().double().contiguous()
        nb = name.encode()
        body += struct.pack("<I", len(nb)) + nb + struct.pack("<I", t.dim())
        for d in t.shape:
            body += struct.pack("<q", d)
        flat = t.reshape(-1).tolist()
        body += struct.pack("<Q", len(flat)) + struct.pack("<%dd" % len(flat), *flat)
    body += struct.pack("<I", zlib.crc32(bytes(body)) & 0xFFFFFFFF)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(body)
    os.replace(tmp, path)


def main():
    torch.set_default_dtype(torch.float64)
    out = {}
    out["traj.steps"] = torch.tensor([float(TRAJ["steps"])])
    out["traj.lr"] = torch.tensor([TRAJ["lr"]])
    out["traj.weight_decay"] = torch.tensor([TRAJ["weight_decay"]])
    out["traj.clip"] = torch.tensor([TRAJ["clip"]])
    run_case("film/", dict(TINY, head=0), 11, out)
    run_case("concat/", dict(TINY, head=1), 12, out)
    run_case("residual/", dict(TINY, head=0, residual_hidden=10, residual_scale=0.3), 13, out)
    run_case("gain/", dict(TINY, head=0, residual_hidden=7, residual_scale=0.4, residual_gain=1), 14, out)
    run_case("gainw/", dict(TINY, head=0, residual_hidden=7, residual_scale=0.4, residual_gain=1, residual_raw_w=1), 15, out)
    run_case("gaint/", dict(TINY, head=0, residual_hidden=7, residual_scale=0.4, residual_gain=1, residual_raw_w=1,
                            residual_task=1), 16, out)
    run_case("gainto/", dict(TINY, head=0, residual_hidden=7, residual_scale=0.4, residual_gain=1, residual_raw_w=1,
                             residual_task_offset=1), 17, out)
    run_case("gaints/", dict(TINY, head=0, residual_hidden=7, residual_scale=0.4, residual_gain=1, residual_raw_w=1,
                             residual_task_offset=1, residual_task_slope=1), 18, out)
    run_case("gainlin/", dict(TINY, head=0, residual_hidden=1, residual_scale=0.4, residual_gain=1,
                              residual_task_offset=1, residual_task_slope=1, residual_linear=1), 19, out)
    path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(os.path.abspath(__file__)), "golden.bin")
    write_golden(path, out)
    print("wrote %s (%d tensors, %d bytes), torch %s" % (path, len(out), os.path.getsize(path), torch.__version__))


if __name__ == "__main__":
    main()
