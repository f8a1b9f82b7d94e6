"""Moving interface data between the fluid and solid parts of one conforming mesh.

Both parts are submeshes of one mesh, so their interface vertices and
higher-order dof positions coincide. Data are matched by position: every rank
contributes the values it owns at interface points, the (small) interface
tables are gathered on all ranks, and each rank reads what it needs by a key
made from the rounded coordinates. The interface vector is therefore
replicated, in one canonical order (sorted keys), which the coupling
acceleration works on identically on every rank.
"""
from __future__ import annotations

import numpy as np

KEY_RESOLUTION = 1e-7  # coordinates rounded to this (mesh units, mm) to form keys


def keys(coords: np.ndarray, axes) -> np.ndarray:
    """Integer keys of points from the coordinates along ``axes``."""
    c = np.round(np.asarray(coords)[:, list(axes)] / KEY_RESOLUTION).astype(np.int64)
    return c


def allgather_table(comm, k: np.ndarray, values: np.ndarray):
    """Gather (keys, values) from all ranks, drop duplicates, sort by key."""
    ks = comm.allgather(k)
    vs = comm.allgather(values)
    K = np.concatenate(ks) if ks else k
    V = np.concatenate(vs) if vs else values
    if K.size == 0:
        return K, V
    _, first = np.unique(K, axis=0, return_index=True)
    order = first[np.lexsort(K[first].T[::-1])]
    return K[order], V[order]


def lookup(table_keys: np.ndarray, k: np.ndarray, what: str) -> np.ndarray:
    """Row index in ``table_keys`` of each key in ``k``; raises if a key is missing."""
    if k.size == 0:
        return np.zeros(0, dtype=np.int64)
    d = {tuple(row): i for i, row in enumerate(table_keys)}
    try:
        return np.array([d[tuple(row)] for row in k], dtype=np.int64)
    except KeyError as exc:
        raise RuntimeError(f"{what}: no interface point at {np.array(exc.args[0]) * KEY_RESOLUTION} "
                           "(the fluid mesh must have vertical columns of nodes under the interface "
                           "vertices, and both parts must share the interface)") from None
