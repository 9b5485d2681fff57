"""Nearest-neighbour queries in 3-D point sets (model points, mm): the KD-tree behind ADD-S and the symmetry search.

The tree is pykdtree's: the same exact neighbours and distances as scipy's ``cKDTree`` (tests/test_geometry.py
checks them against each other), in fewer CPU seconds; `benchmarks/nearest_points.py` measures both on the ADD-S
queries of a data set's model. Queries run on ``$OMP_NUM_THREADS`` threads (all cores when it is unset).
"""

from __future__ import annotations

import numpy as np
from pykdtree.kdtree import KDTree
from scipy.spatial import cKDTree

__all__ = ["KDTree", "leaf_order", "nearest", "point_tree"]


def point_tree(points: np.ndarray) -> KDTree:
    """KD-tree of points (N,3), kept in float64 (the tree holds its own C-contiguous copy)."""
    return KDTree(np.array(points, dtype=np.float64, order="C", copy=True))


def leaf_order(points: np.ndarray) -> np.ndarray:
    """The points (N,3) in the leaf order of a KD-tree (a C-contiguous float64 copy): neighbours in space are
    neighbours in the array, so that queries made in this order visit the same leaves one after another (scipy's
    tree gives the order; pykdtree does not expose its own)."""
    points = np.asarray(points, dtype=np.float64)
    return np.ascontiguousarray(points[cKDTree(points, leafsize=32, balanced_tree=False).indices])


def nearest(tree: KDTree, x: np.ndarray, k: int = 1, upper_mm: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest tree points of each point of x (M,3): (distances mm, indices), (M,) for k=1 else (M,k).

    ``upper_mm``: a neighbour farther than this is not searched for; it comes back as distance ``inf`` and index
    ``tree.n`` (scipy's ``distance_upper_bound`` convention). Indices are ``np.intp``, ready to index with.
    """
    query = np.ascontiguousarray(x, dtype=np.float64)
    bound = None if np.isinf(upper_mm) else float(upper_mm)
    d, j = tree.query(query, k=k, distance_upper_bound=bound)
    d, j = np.array(d, dtype=np.float64), np.array(j, dtype=np.intp)
    missing = j >= tree.n  # past upper_mm, or k above the tree's size (pykdtree: index 2³²−1, distance √DBL_MAX)
    d[missing], j[missing] = np.inf, tree.n
    return d, j
