"""Lossless clustering of individual histories (Oliehoek et al. 2009).

Two histories θ^i, θ'^i of agent i are merged when P(s, θ^{−i} | θ^i) = P(s, θ^{−i} | θ'^i)
for all (s, θ^{−i}): then the joint beliefs b(θ^i, θ^{−i}) and b(θ'^i, θ^{−i}) are equal for
every θ^{−i}, everything that follows has the same conditional distribution under any
continuation, and both histories have the same value under the same continuation (the belief
terms −α g(b) included, as they depend on the history only through the joint belief).
Giving them one continuation loses nothing; histories of probability zero form one cluster.
"""

from __future__ import annotations

import numpy as np

#: Decimals the conditional distributions are rounded to before two histories are compared.
CLUSTER_DECIMALS = 12


def cluster_histories(p: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Merge probabilistically equivalent histories of every agent (lossless clustering).

    ``p[H_1, …, H_n, s]`` → (clustered mass ``p'[C_1, …, C_n, s]``, per agent the map
    history → cluster). Agents are clustered in turn; zero-mass histories form one cluster.
    """
    n = p.ndim - 1
    maps = []
    for i in range(n):
        x = np.moveaxis(p, i, 0)
        H = x.shape[0]
        flat = x.reshape(H, -1)
        mass = flat.sum(axis=1)
        keys: dict[bytes, int] = {}
        cmap = np.empty(H, dtype=np.int64)
        zero_cluster = -1
        normed = np.round(flat / np.where(mass > 0, mass, 1.0)[:, None], CLUSTER_DECIMALS) + 0.0
        for h in range(H):
            if mass[h] <= 0.0:
                if zero_cluster < 0:
                    zero_cluster = len(keys)
                    keys[b"zero"] = zero_cluster
                cmap[h] = zero_cluster
                continue
            k = normed[h].tobytes()
            c = keys.get(k)
            if c is None:
                c = keys[k] = len(keys)
            cmap[h] = c
        nc = len(keys)
        if nc < H:  # sum each cluster's rows in history order (reduceat: np.add.at is slow)
            order = np.argsort(cmap, kind="stable")
            starts = np.flatnonzero(np.r_[True, np.diff(cmap[order]) != 0])
            merged = np.add.reduceat(flat[order], starts, axis=0).reshape((nc,) + x.shape[1:])
            p = np.moveaxis(merged, 0, i)
        maps.append(cmap)
    return p, maps
