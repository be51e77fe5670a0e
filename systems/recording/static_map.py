"""An OctoMap map (``.bt``) as a static obstacle map: its occupied leaves
as an :class:`ObstacleOctree` that the distance systems take as they take
the fused tree (``ObstacleDistance``'s ``octree`` input; a
``ConstantValueSource`` holds it in a diagram).

Any ``.bt`` at any resolution: pruned occupied nodes (OctoMap merges eight
equal children into their parent) are expanded into leaves of the map's
resolution, so every occupied voxel is one leaf box. The map holds no
free or unknown space; only its occupied leaves are obstacles. Reading the
file needs ``octomap-python``.
"""

import numpy as np
from pydrake.math import RigidTransform

from closerange.systems.mapping.obstacle_octree import (
    OCCUPIED,
    ObstacleOctree,
)


class LeafSet:
    """A sparse set of equal leaves in frame B (the map's frame), with the
    queries of :class:`LeafGrid` that the tree and the distance use.

    keys: (n, 3) int64 voxel indices, leaf (i, j, k) being the box
    [i, i + 1) h x [j, j + 1) h x [k, k + 1) h (OctoMap's voxels).
    """

    def __init__(self, keys, leaf_size):
        keys = np.unique(np.asarray(keys, np.int64).reshape(-1, 3), axis=0)
        self.leaf_size = float(leaf_size)
        self.keys = keys
        self.n_leaves = len(keys)
        self.shape = (self.n_leaves,)
        if self.n_leaves:
            self.lo_B = keys.min(axis=0) * self.leaf_size
            self.hi_B = (keys.max(axis=0) + 1) * self.leaf_size
        else:
            self.lo_B = self.hi_B = np.zeros(3)
        self._codes = self._encode(keys)  # sorted (np.unique sorts rows)

    @staticmethod
    def _encode(keys):
        k = keys + 2**20  # 21 bits per axis
        return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]

    def centres_B(self, flat_indices=None):
        """(N, 3) leaf centres in B [m]."""
        keys = self.keys if flat_indices is None else self.keys[flat_indices]
        return (keys + 0.5) * self.leaf_size

    def flat_index_B(self, p_B):
        """Index of the leaf holding each (N, 3) point in B; -1 where the
        point is in no leaf of the set."""
        keys = np.floor(np.asarray(p_B, float) / self.leaf_size)
        codes = self._encode(keys.astype(np.int64))
        i = np.searchsorted(self._codes, codes)
        i = np.minimum(i, max(self.n_leaves - 1, 0))
        found = (self.n_leaves > 0) & (self._codes[i] == codes)
        return np.where(found, i, -1)


def occupied_keys_from_bt(path):
    """(keys (n, 3) of every occupied leaf at the map's resolution,
    resolution [m]) of an OctoMap ``.bt`` file."""
    try:
        import octomap
    except ImportError:
        raise ImportError(
            "reading a .bt map needs octomap-python (pip install "
            "octomap-python)"
        ) from None
    tree = octomap.OcTree(0.1)
    if not tree.readBinary(str(path).encode()):
        raise ValueError(f"{path}: not a readable OctoMap .bt file")
    h = tree.getResolution()
    centres, sizes = [], []
    for leaf in tree.begin_leafs():
        if tree.isNodeOccupied(leaf):
            centres.append(leaf.getCoordinate())
            sizes.append(leaf.getSize())
    if not centres:
        return np.zeros((0, 3), np.int64), h
    centres = np.asarray(centres, float)
    sizes = np.asarray(sizes, float)
    parts = []
    for size in np.unique(sizes):
        n = int(round(size / h))  # a node of depth d spans 2^(16 - d) leaves
        first = np.rint((centres[sizes == size] - size / 2) / h).astype(
            np.int64
        )
        offsets = np.stack(
            np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1
        ).reshape(-1, 3)
        parts.append((first[:, None, :] + offsets[None]).reshape(-1, 3))
    return np.concatenate(parts), h


def obstacle_map_from_bt(path, X_WB=None):
    """The occupied leaves of a ``.bt`` map as a static ObstacleOctree in
    frame B = the map's frame, posed at ``X_WB`` in the world (identity by
    default). Every leaf is OCCUPIED, in the close range and observed."""
    keys, h = occupied_keys_from_bt(path)
    leaves = LeafSet(keys, h)
    n = leaves.n_leaves
    return ObstacleOctree(
        leaves,
        RigidTransform() if X_WB is None else X_WB,
        np.full(n, OCCUPIED, np.uint8),
        np.ones(n, bool),
        np.ones(n, bool),
        np.zeros((0, n), np.uint8),
        np.zeros(0, np.int64),
        False,
        0.0,
    )
