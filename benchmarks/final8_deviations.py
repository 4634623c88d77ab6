"""Is there anything better than ``cameras_only`` at 8 MAVs on 8 locations, h = 3, objective
``final``? Every one-MAV radar deviation conditioned on the MAV's *own* observation history,
and an oracle that sees the whole joint belief (docs/approximate.md, issue #18).

On one common batched Monte-Carlo sample (``graph_mc.EpisodeSampler``, N episodes, seed
``--seed``) of ``cameras_only`` (every MAV's policy graph a full tree, so a node is an own
history), for every MAV i:

* **stage 2**: per own history ψ = (z_1, z_2) (64 classes) the paired difference
  Δ_e = G_e(MAV i radar at t = 2) − G_e(camera) over the episodes of ψ (common uniforms: same
  s_3 and z_3 draws); the best class (mean ± standard error) and the gain of the best
  own-history rule, Σ_ψ max(0, Σ_{e∈ψ} Δ_e) / N (in-sample: biased up, never down);
* **stage 1**: the same per own history z_1 (8 classes), camera at t = 2 after it;
* **entropy split**: E[H(b_3)] = E[H(status | ·)] + E[H(location | status, ·)] (what a
  bound that reveals the status or the location gives away);
* **oracle** (``--oracle-episodes`` b_2's, ``--oracle-draws`` (s_2, s_3, z_3) draws per b_2 from
  the exact joint belief b_2): Δ_i(b_2) = E[R − H(b_3) | b_2, MAV i radar] − E[… | camera];
  E[max(0, max_i Δ_i(b_2))] bounds (up to its sampling noise, which only raises it) what any
  rule that switches one MAV's radar on at t = 2 can gain, even one that knows b_2 (Jensen:
  max(0, ·) is convex and the estimate unbiased); the same with the 28 radar pairs added.

    OPENBLAS_NUM_THREADS=1 python benchmarks/final8_deviations.py
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rhodec_mav.domains.mav_tracking import mav_tracking_model, spread_positions  # noqa: E402
from rhodec_mav.graph_mc import EpisodeSampler, LocalGraph, _draw  # noqa: E402


def tree_graph(Z: int) -> LocalGraph:
    """cameras_only for h = 3 as a full tree graph: node of stage t = own history index."""
    return LocalGraph([np.zeros(1, np.int64), np.zeros(Z, np.int64), np.zeros(Z * Z, np.int64)],
                      [np.arange(Z).reshape(1, Z), np.arange(Z * Z).reshape(Z, Z)], Z)


def classes(node: np.ndarray, d: np.ndarray, k: int) -> tuple[int, float, float, float]:
    """Best class (index, mean, standard error) and Σ_class max(0, Σ d) / N."""
    cnt = np.bincount(node, minlength=k)
    sm = np.bincount(node, weights=d, minlength=k)
    sq = np.bincount(node, weights=d * d, minlength=k)
    c = np.maximum(cnt, 1)
    mean = sm / c
    se = np.sqrt(np.maximum(sq / c - mean**2, 0) / c)
    mean[cnt < 30] = -np.inf
    q = int(np.argmax(mean))
    return q, float(mean[q]), float(se[q]), float(np.maximum(sm, 0).sum() / len(d))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--oracle-episodes", type=int, default=4000)
    ap.add_argument("--oracle-draws", type=int, default=250)
    args = ap.parse_args(argv)
    n = L = 8
    h = 3
    m = mav_tracking_model(mav_positions=spread_positions(n, L), n_locations=L,
                           objective="final")
    base = [tree_graph(L) for _ in range(n)]
    N = args.episodes
    smp = EpisodeSampler(m, h, N, args.seed)
    traj = smp.run(base, record=True)
    print(f"cameras_only: {traj.total.mean():.4f} ± "
          f"{1.96 * traj.total.std(ddof=1) / math.sqrt(N):.4f} ({N} episodes, seed {args.seed})")
    # where the final entropy sits: status vs location given status (b_3 of cameras_only)
    _, _, b3, _ = smp.step(base, 2, np.arange(N), traj.s[2], traj.b[2], traj.nodes[2])

    def ent(p: np.ndarray) -> np.ndarray:
        return -(np.where(p > 0, p * np.log2(np.maximum(p, 1e-300)), 0.0)).sum(axis=1)

    h_all, h_status = ent(b3), ent(b3.reshape(N, 2, L).sum(axis=2))
    print(f"E[H(b_3)] = {h_all.mean():.4f} bits = E[H(status)] {h_status.mean():.4f} + "
          f"E[H(location | status)] {(h_all - h_status).mean():.4f}")
    print("| MAV | stage 2: best own history (z1, z2) | Δ mean ± se | best rule gain (in-sample) "
          "| stage 1: best z1 | Δ mean ± se | best rule gain (in-sample) |")
    print("|---|---|---|---|---|---|---|")
    ep = np.arange(N)
    for i in range(n):
        cols = [str(i)]
        for t in (2, 1):
            g = []
            for a in (0, 1):
                r, s2, b2, z = smp.step(base, t, ep, traj.s[t], traj.b[t], traj.nodes[t],
                                        agent=i, action=np.full(N, a))
                if t == 2:
                    g.append(r - smp._cost(b2))
                else:
                    nodes = smp.advance(base, t, traj.nodes[t], z)
                    g.append(r + smp.rollout(base, t + 1, ep, s2, b2, nodes))
            q, mu, se, gain = classes(traj.nodes[t][:, i], g[1] - g[0], L**t)
            hist = f"({q // L}, {q % L})" if t == 2 else f"({q})"
            cols += [hist, f"{mu:+.4f} ± {se:.4f}", f"{gain:+.5f}"]
        print("| " + " | ".join(cols) + " |", flush=True)
    # the oracle: K draws of (s_2 ~ b_2, s_3, z_3) per recorded b_2
    No, K = min(args.oracle_episodes, N), args.oracle_draws
    rows = np.repeat(np.arange(No), K)
    B = traj.b[2][rows]
    one = EpisodeSampler(m, 1, No * K, args.seed + 99)
    s = _draw(np.cumsum(B, axis=1), one.u0)
    nodes0 = np.zeros((No * K, n), np.int64)
    e = np.arange(No * K)
    vals = []
    radar_sets = [(), *((i,) for i in range(n)),
                  *((i, j) for i in range(n) for j in range(i + 1, n))]
    for radars in radar_sets:
        graphs = [g.copy() for g in base]
        for i in radars:
            graphs[i].actions[0][:] = 1  # the one-step sampler's stage 0 is stage 2
        r, _, b3, _ = one.step(graphs, 0, e, s, B, nodes0)
        vals.append((r - one._cost(b3)).reshape(No, K).mean(axis=1))
    P = np.array(vals[1 + n:]) - vals[0]
    D = np.array(vals[1:1 + n]) - vals[0]
    print(f"\noracle ({No} b_2, {K} draws each): per MAV E[max(0, Δ_i)] = "
          + ", ".join(f"{np.maximum(D[i], 0).mean():.4f}" for i in range(n))
          + f"; E[max(0, max_i Δ_i)] = {np.maximum(D.max(axis=0), 0).mean():.4f}; "
          f"mean Δ_i from {D.mean(axis=1).min():+.4f} to {D.mean(axis=1).max():+.4f}")
    print(f"oracle over the {len(P)} radar pairs too (interference): E[max(0, max Δ)] = "
          f"{np.maximum(np.vstack([D, P]).max(axis=0), 0).mean():.4f}; best pair mean Δ "
          f"{P.mean(axis=1).max():+.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
