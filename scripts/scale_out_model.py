#!/usr/bin/env python3
"""The scale-out cost model of docs/scale-out.md: projected wall times of `reproduce --full`
and of one GRPO iteration on N nodes of c cores, from the figures tests/mpi/bench_scale_out.sh
measured on this machine. Writes a Markdown table and an SVG plot; standard library only.

Usage: scripts/scale_out_model.py MEASURED.json OUT.md OUT.svg [--bandwidth-gbit 10] [--latency-us 20]

The model (every input but the network is measured; see docs/scale-out.md):
  episodes   n episodes over C = N*c cores: ceil(n / C) episodes' time, but no less than the
             longest episode (3x the mean: the 200-step horizon against a mean of ~60)
  BC step    its compute (one core) over P parts on P cores, plus the all-gather of every
             part's gradient (4 bytes per weight per part) to every rank at the network's
             bandwidth (the bit-exact reduction); the best P, or BC on one node alone
  GRPO       its rollouts as episodes (a batch of groups * size), the replicated update, and
             the all-gather of every rollout to every rank
"""
import json
import math
import sys


def args():
    a = sys.argv[1:]
    opts = {"--bandwidth-gbit": 10.0, "--latency-us": 20.0}
    pos = []
    i = 0
    while i < len(a):
        if a[i] in opts:
            opts[a[i]] = float(a[i + 1])
            i += 2
        else:
            pos.append(a[i])
            i += 1
    if len(pos) != 3:
        sys.exit(__doc__)
    return pos, opts


def main():
    (measured, out_md, out_svg), opts = args()
    m = json.load(open(measured))
    bw = opts["--bandwidth-gbit"] * 1e9 / 8  # bytes/s
    lat = opts["--latency-us"] * 1e-6
    ep = m["eval"]["seconds_per_episode_per_core"]  # wall s of one episode on one core
    bc = m["bc"]
    step_core = bc["one_thread_ms_per_step"] / 1000  # one BC step's compute on one core
    grad_bytes = bc["params"] * 4
    g = m["grpo"]
    # GRPO on this machine (2 cores): rollouts took w2_rollout_s on 2 workers -> core-seconds
    roll_core = 2 * g["w2_rollout_s"]
    update = g["w2_update_s"]  # replicated on every rank: it does not shrink with ranks
    # the rollouts' all-gather: at 2 ranks each received half of an iteration's rollouts
    share_bytes = 2 * g["np2_share_bytes_received"]
    # a BC step split in P parts costs step_core * eff / P on P cores: eff from the measured
    # 1-thread and 2-thread steps (2 parts on 2 threads against 2 parts on 1 thread)
    eff = max(1.0, 2 * bc["two_threads_ms_per_step"] / bc["one_thread_ms_per_step"])

    # reproduce --full's work, counted from its steps (app/cmd_reproduce.cc; docs/benchmark.md):
    eval_eps = 70700 + 14 * 30 * 7 + 700  # tables + validations + the recipe's test evaluation
    demo_eps = 14 * (100 + 60) + 7 * 180 + 5 * 180  # clean + styled + two targeted rounds (typical)
    demo_ep_core = ep * 2.0  # a demonstration renders every step; an evaluation 1 in 2
    bc_steps = (56000 + 10000 + 3000) + 3 * (56000 + 10000) + 3000
    grpo_iters = 6 * 60
    morl_iters = 8 * 24
    morl_iter_core = 2 * 4.2 * 0.8  # measured 4.2 s per iteration on 2 cores, ~80 % episodes

    TAIL = 3.0  # the longest episode against the mean: the 200-step horizon over a mean of ~60

    def episodes(n_eps, core_s, C):
        # the work over C cores, but no less than the longest episode
        return max(math.ceil(n_eps / C) * core_s, TAIL * core_s)

    def allgather(bytes_per_rank, N):
        return 0.0 if N == 1 else (N - 1) * bytes_per_rank / bw + math.ceil(math.log2(N)) * lat

    def bc_step(N, c):
        # the best of: BC on one node (parts = its cores, no network), or P parts (N <= P <=
        # min(C, batch)) dealt over the N nodes with every part's gradient sent to every rank
        best = (step_core * eff / min(c, 32), step_core * eff / min(c, 32), 0.0)
        for P in range(2, min(N * c, 32) + 1):
            if N == 1:
                break
            compute = step_core * eff / P  # P parts on min(N, P) ranks of c threads each
            comm = (P - P / N) * grad_bytes / bw + math.ceil(math.log2(N)) * lat  # every part reaches every rank
            if compute + comm < best[0]:
                best = (compute + comm, compute, comm)
        return best

    def grpo_iter(N, c):
        C = N * c
        roll = episodes(32, roll_core / 32, C)
        comm = allgather(share_bytes / N, N) if N > 1 else 0.0
        return roll + update + comm, roll, update, comm

    def full(N, c):
        C = N * c
        t = episodes(eval_eps, ep, C) + episodes(demo_eps, demo_ep_core, C)
        t += bc_steps * bc_step(N, c)[0]
        t += grpo_iters * grpo_iter(N, c)[0]
        t += morl_iters * (morl_iter_core / min(C, 8) + 0.2 * 4.2)
        return t

    rows = []
    for c in (2, 32):
        for N in (1, 8, 16, 64):
            s, comp, comm = bc_step(N, c)
            gi = grpo_iter(N, c)
            rows.append((N, c, full(N, c) / 3600, gi[0], gi[1], gi[2], gi[3], s * 1000, comm * 1000))
    md = [
        "| nodes × cores | `reproduce --full` (h) | GRPO iteration (s): total | rollouts | update | sharing | BC step (ms) | of it, gradient all-gather (ms) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for N, c, fh, gt, gr, gu, gc, bs, bcomm in rows:
        md.append(f"| {N} × {c} | {fh:.2f} | {gt:.2f} | {gr:.2f} | {gu:.2f} | {gc:.3f} | {bs:.1f} | {bcomm:.1f} |")
    md.append("")
    md.append(f"Network assumed: {opts['--bandwidth-gbit']:g} Gbit/s, {opts['--latency-us']:g} µs per hop. "
              f"Inputs (measured, `{measured}`): {ep:.3f} s per evaluation episode per core, "
              f"{step_core * 1000:.1f} ms per BC step on one core, {bc['params']} weights "
              f"({grad_bytes / 1e6:.2f} MB per part's gradient), GRPO rollouts {roll_core:.1f} core-s and update "
              f"{update:.2f} s per iteration, {share_bytes / 1e6:.1f} MB of rollouts all-gathered per iteration.")
    open(out_md, "w").write("\n".join(md) + "\n")

    # the plot: projected hours of reproduce --full against nodes, for 2 and 32 cores, with
    # perfect scaling from one node for comparison
    Ns = [1, 2, 4, 8, 16, 32, 64]
    series = {}
    for c in (2, 32):
        series[f"{c} cores/node"] = [full(N, c) / 3600 for N in Ns]
        series[f"{c} cores/node, linear"] = [full(1, c) / 3600 / N for N in Ns]
    W, H, L, B, T, R = 640, 400, 70, 50, 30, 180
    lo = math.log10(min(min(v) for v in series.values()) * 0.8)
    hi = math.log10(max(max(v) for v in series.values()) * 1.2)
    def X(n):
        return L + (math.log2(n) / math.log2(Ns[-1])) * (W - L - R)
    def Y(h):
        return T + (hi - math.log10(h)) / (hi - lo) * (H - T - B)
    colors = {"2": "#1f77b4", "32": "#d62728"}
    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<text x="{L}" y="18" font-size="14">reproduce --full, projected wall time</text>']
    for n in Ns:
        svg.append(f'<line x1="{X(n):.1f}" y1="{T}" x2="{X(n):.1f}" y2="{H - B}" stroke="#eee"/>')
        svg.append(f'<text x="{X(n):.1f}" y="{H - B + 16}" text-anchor="middle">{n}</text>')
    for e in range(math.floor(lo), math.ceil(hi) + 1):
        for k in (1, 2, 5):
            h = k * 10 ** e
            if lo <= math.log10(h) <= hi:
                svg.append(f'<line x1="{L}" y1="{Y(h):.1f}" x2="{W - R}" y2="{Y(h):.1f}" stroke="#eee"/>')
                svg.append(f'<text x="{L - 6}" y="{Y(h) + 4:.1f}" text-anchor="end">{h:g}</text>')
    svg.append(f'<text x="{(L + W - R) / 2}" y="{H - 12}" text-anchor="middle">nodes (log scale)</text>')
    svg.append(f'<text x="16" y="{(T + H - B) / 2}" transform="rotate(-90 16 {(T + H - B) / 2})" '
               f'text-anchor="middle">hours (log scale)</text>')
    for i, (name, ys) in enumerate(series.items()):
        col = colors[name.split()[0]]
        dash = ' stroke-dasharray="5,4"' if "linear" in name else ""
        pts = " ".join(f"{X(n):.1f},{Y(h):.1f}" for n, h in zip(Ns, ys))
        svg.append(f'<polyline points="{pts}" fill="none" stroke="{col}" stroke-width="2"{dash}/>')
        ly = T + 20 + 18 * i
        svg.append(f'<line x1="{W - R + 10}" y1="{ly}" x2="{W - R + 34}" y2="{ly}" stroke="{col}" stroke-width="2"{dash}/>')
        svg.append(f'<text x="{W - R + 40}" y="{ly + 4}">{name}</text>')
    svg.append("</svg>")
    open(out_svg, "w").write("\n".join(svg) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
