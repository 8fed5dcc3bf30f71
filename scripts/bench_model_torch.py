#!/usr/bin/python3
"""PyTorch eager twin of `sieve bench model`: the same architecture and weights, batched.

  build/sieve bench model --save-weights /tmp/bench.ckpt --json cpp.json
  /usr/bin/python3 scripts/bench_model_torch.py --checkpoint /tmp/bench.ckpt --json torch.json

Run with Debian's /usr/bin/python3 (python3-torch). Debian's torch calls whatever
libblas.so.3 is selected: install libopenblas0-pthread first, or it runs on the reference
BLAS (~6 GFLOP/s) and the comparison means nothing; the script prints the BLAS it found.
Times forward (no grad) and a training step (forward + backward + AdamW) at each keep ratio,
batch 1 and 32, with 1 and 2 intra-op threads; best of 10 rounds, as the C++ bench.
"""
import argparse
import json
import math
import os
import struct
import sys
import time
import zlib

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "policy", "reference"))
import policy_ref  # noqa: E402  (param_specs, counter_uniform)


def read_checkpoint(path, with_vocabulary=False):
    """Parses policy/checkpoint.h's format: returns (config dict, {name: float32 tensor}), and
    the tokenizer's words in id order after them when with_vocabulary."""
    data = open(path, "rb").read()
    if data[:8] != b"SIEVEPOL":
        raise SystemExit("%s: not a Sieve checkpoint" % path)
    if struct.unpack_from("<I", data, len(data) - 4)[0] != zlib.crc32(data[:-4]) & 0xFFFFFFFF:
        raise SystemExit("%s: checksum mismatch" % path)
    pos = 12

    def u32():
        nonlocal pos
        v = struct.unpack_from("<I", data, pos)[0]
        pos += 4
        return v

    def string():
        nonlocal pos
        n = u32()
        s = data[pos:pos + n].decode()
        pos += n
        return s

    cfg = {}
    for _ in range(u32()):
        k = string()
        cfg[k] = struct.unpack_from("<d", data, pos)[0]
        pos += 8
    for k in list(cfg):  # policy/checkpoint.cc's config_pairs: these three are reals, the rest integers
        if k not in ("prune_tau", "log_std_init", "residual_scale"):
            cfg[k] = int(cfg[k])
    vocabulary = [string() for _ in range(u32())]
    string()  # metadata
    groups = {}
    for _ in range(u32()):
        gname = string()
        tensors = {}
        for _ in range(u32()):
            name = string()
            nd = u32()
            shape = struct.unpack_from("<%dq" % nd, data, pos)
            pos += 8 * nd
            n = struct.unpack_from("<Q", data, pos)[0]
            pos += 8
            t = torch.frombuffer(bytearray(data[pos:pos + 4 * n]), dtype=torch.float32).reshape(shape)
            pos += 4 * n
            tensors[name] = t.clone()
        groups[gname] = tensors
    if with_vocabulary:
        return cfg, groups["policy"], vocabulary
    return cfg, groups["policy"]


class BatchedPolicy:
    """The policy of policy/policy.h, batched over samples that share k and instruction length."""

    def __init__(self, cfg, P):
        self.c, self.P = cfg, P

    def lin(self, x, n):
        return F.linear(x, self.P[n + ".w"], self.P[n + ".b"])

    def ln(self, x, n):
        return F.layer_norm(x, (x.shape[-1],), self.P[n + ".g"], self.P[n + ".b"], eps=1e-5)

    def forward(self, images, tokens, state, pref, k, sigma, seed):
        c, P = self.c, self.P
        B, V, S = images.shape[0], c["num_views"], c["image_size"]
        Ps, D, NH, H = c["patch_size"], c["d_model"], c["num_heads"], c["chunk"]
        pps = S // Ps
        Np = pps * pps
        N = V * Np
        x = images.reshape(B, V, pps, Ps, pps, Ps, 3).permute(0, 1, 2, 4, 3, 5, 6)
        patches = x.reshape(B, N, Ps * Ps * 3) / 255.0 * 2.0 - 1.0
        n_idx = torch.arange(N)
        vis = self.lin(patches, "vis.patch") + P["vis.pos"][n_idx % Np] + P["vis.view"][n_idx // Np]
        L = tokens.shape[1]
        instr = P["instr.tok"][tokens] + P["instr.pos"][:L]
        kk = F.normalize(vis @ P["prune.wk"].T, dim=-1, eps=1e-12)
        q = F.normalize(instr @ P["prune.wq"].T, dim=-1, eps=1e-12)
        g = torch.sigmoid(instr @ P["prune.gate.w"] + P["prune.gate.b"])
        qbar = (g[..., None] * q).sum(1) / (g.sum(1, keepdim=True) + 1e-6)
        s = (kk @ qbar[..., None])[..., 0]
        sn = s + self.noise(N, sigma, seed)
        idx = torch.topk(sn, k, dim=1).indices.sort(dim=1).values
        m_soft = k * torch.softmax(sn / c["prune_tau"], dim=1)
        m = 1.0 + (m_soft - m_soft.detach())
        kept = torch.gather(vis, 1, idx[..., None].expand(B, k, D)) * torch.gather(m, 1, idx)[..., None]
        st = self.lin(state, "seq.state")[:, None]
        x = torch.cat([P["seq.bos"].expand(B, 1, D), kept, instr, st, P["seq.query"].expand(B, H, D)], 1)
        T, dh = x.shape[1], D // NH
        for l in range(c["num_layers"]):
            n = "blocks.%d" % l
            h = self.ln(x, n + ".ln1")
            qkv = self.lin(h, n + ".attn.qkv").reshape(B, T, 3, NH, dh).permute(2, 0, 3, 1, 4)
            att = torch.softmax(qkv[0] @ qkv[1].transpose(-1, -2) / math.sqrt(dh), dim=-1)
            y = (att @ qkv[2]).transpose(1, 2).reshape(B, T, D)
            x = x + self.lin(y, n + ".attn.proj")
            h = F.gelu(self.lin(self.ln(x, n + ".ln2"), n + ".mlp.fc"), approximate="tanh")
            x = x + self.lin(h, n + ".mlp.proj")
        z = self.ln(x[:, -H:], "lnf").reshape(B, H * D)
        bags = policy_ref.instruction_bags(tokens.tolist(), c) if any(c.get(k, 0) for k in ("residual_task", "residual_task_offset", "residual_task_slope")) else None
        return torch.tanh(policy_ref.head(z, pref, P, c, bags))

    _noise_cache = {}

    def noise(self, N, sigma, seed):
        key = (N, sigma, seed)
        if key not in self._noise_cache:
            self._noise_cache[key] = torch.tensor(
                [sigma * (policy_ref.counter_uniform(seed, n) - 0.5) for n in range(N)], dtype=torch.float32)
        return self._noise_cache[key]


def best_of(fn, min_seconds):
    """(wall, process CPU) seconds per call: the best of 10 rounds, as the C++ bench."""
    fn()
    best, best_cpu = 1e30, 1e30
    for _ in range(10):
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            fn()
            n += 1
            t = time.perf_counter()
            if t - t0 >= min_seconds / 10 and n >= 2:
                break
        best = min(best, (t - t0) / n)
        best_cpu = min(best_cpu, (time.process_time() - c0) / n)
    return best, best_cpu


def blas_name():
    try:
        return os.path.realpath("/etc/alternatives/libblas.so.3-x86_64-linux-gnu")
    except OSError:
        return "unknown"


def check_against_reference(cfg, P):
    """The batched twin must compute what the reference (checked against the C++ by the
    golden test) computes: same weights, 2 samples, keep 0.45 with noise, float64."""
    P64 = {n: t.double() for n, t in P.items()}
    g = torch.Generator().manual_seed(3)
    B, V, S = 2, cfg["num_views"], cfg["image_size"]
    images = torch.randint(0, 256, (B, V, S, S, 3), generator=g).double()
    tokens = torch.randint(2, cfg["vocab_size"], (B, 4), generator=g)
    state = torch.rand(B, cfg["state_dim"], generator=g, dtype=torch.float64)
    pref = torch.tensor([[0.2, 0.8], [0.6, 0.4]], dtype=torch.float64)
    N = V * (S // cfg["patch_size"]) ** 2
    k = int(math.floor(0.45 * N + 1e-9))
    twin = BatchedPolicy(cfg, P64).forward(images, tokens, state, pref, k, 0.01, 42)
    pc = dict(keep_ratio=0.45, k=-1, noise=True, sigma=0.01, seed=42)
    ref, _, _, _, _ = policy_ref.forward(P64, cfg, dict(images=images, tokens=tokens.tolist(),
                                                        state=state, pref=pref, prune=[pc, pc]))
    err = (twin - ref).abs().max().item()
    print("batched twin vs reference: max |diff| = %.3g" % err)
    if err > 1e-9:
        raise SystemExit("the batched PyTorch twin disagrees with the reference model")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", required=True, help="from `sieve bench model --save-weights`")
    ap.add_argument("--json", help="write results here")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--keep", default="1.0,0.7,0.5,0.45,0.3")
    ap.add_argument("--batch", default="1,32")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--words", type=int, default=4, help="instruction length (as the C++ bench)")
    a = ap.parse_args()
    cfg, P = read_checkpoint(a.checkpoint)
    check_against_reference(cfg, P)
    torch.manual_seed(0)
    print("torch %s, BLAS %s" % (torch.__version__, blas_name()))
    res = {"torch": torch.__version__, "blas": blas_name(), "rows": []}
    for th in [int(t) for t in a.threads.split(",")]:
        torch.set_num_threads(th)
        A = torch.randn(512, 512)
        Bm = torch.randn(512, 512)
        gw, gc = best_of(lambda: A @ Bm, a.seconds)
        gemm = 2 * 512 ** 3 / (min(gw, gc) if th == 1 else gw) / 1e9
        print("threads %d: torch GEMM 512^3 %.1f GFLOP/s" % (th, gemm))
        res.setdefault("gemm_gflops", {})[str(th)] = gemm
        for B in [int(b) for b in a.batch.split(",")]:
            V, S = cfg["num_views"], cfg["image_size"]
            images = torch.randint(0, 256, (B, V, S, S, 3)).float()
            tokens = torch.randint(2, cfg["vocab_size"], (B, a.words))
            state = torch.rand(B, cfg["state_dim"])
            pref = torch.full((B, cfg["pref_dim"]), 1.0 / cfg["pref_dim"])
            N = V * (S // cfg["patch_size"]) ** 2
            Pt = {n: t.clone().requires_grad_(True) for n, t in P.items()}
            model = BatchedPolicy(cfg, Pt)
            opt = torch.optim.AdamW(list(Pt.values()), lr=1e-6)
            gout = torch.rand(B, cfg["chunk"] * cfg["action_dim"]) - 0.5
            for keep in [float(k) for k in a.keep.split(",")]:
                k = min(max(int(math.floor(keep * N + 1e-9)), 1), N)

                def fwd():
                    with torch.no_grad():
                        model.forward(images, tokens, state, pref, k, 0.01, 42)

                def step():
                    opt.zero_grad(set_to_none=False)
                    out = model.forward(images, tokens, state, pref, k, 0.01, 42)
                    (out * gout).sum().backward()
                    opt.step()

                fw, fc = best_of(fwd, a.seconds)
                sw, sc = best_of(step, a.seconds)
                row = dict(threads=th, batch=B, keep=keep, kept_tokens=k, forward_ms=1e3 * fw,
                           train_step_ms=1e3 * sw, forward_cpu_ms=1e3 * fc, train_step_cpu_ms=1e3 * sc)
                res["rows"].append(row)
                print("threads %d batch %2d keep %.2f (k=%3d): forward %8.3f ms  train step %8.3f ms"
                      " | CPU: forward %8.3f ms  train step %8.3f ms"
                      % (th, B, keep, k, 1e3 * fw, 1e3 * sw, 1e3 * fc, 1e3 * sc))
                sys.stdout.flush()
    if a.json:
        with open(a.json + ".tmp", "w") as f:
            json.dump(res, f, indent=2)
        os.replace(a.json + ".tmp", a.json)


if __name__ == "__main__":
    main()
