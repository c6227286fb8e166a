"""Storage of symmetric tensors as independent components, and the batch shape checks.

The public API of the package takes and returns (n, d, d) arrays (or one (d, d)
tensor). The kernels work on the independent components as contiguous rows,
shape (m, n), m = 3 in 2-D (A11, A22, A12) and m = 6 in 3-D (Voigt order A11,
A22, A33, A23, A13, A12), block by block so that the temporaries stay in cache;
:func:`pack_fabric` / :func:`unpack_fabric` convert between the two.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .errors import FabricError

__all__ = ["SYM_COMPONENTS", "pack_fabric", "unpack_fabric"]

# Independent components, in storage order.
SYM_COMPONENTS: dict[int, tuple[tuple[int, int], ...]] = {
    2: ((0, 0), (1, 1), (0, 1)),
    3: ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)),
}
_DIAG = {2: (0, 1), 3: (0, 1, 2)}


def _index_table(d: int) -> list[list[int]]:
    tab = [[0] * d for _ in range(d)]
    for c, (i, j) in enumerate(SYM_COMPONENTS[d]):
        tab[i][j] = tab[j][i] = c
    return tab


_IDX = {d: _index_table(d) for d in (2, 3)}
_CHUNK = {2: 16384, 3: 8192}  # points per block: temporaries stay in L2
_EXP_CHUNK = {2: 4096, 3: 1024}


def pack_fabric(A: ArrayLike) -> np.ndarray:
    """Independent components of a batch of symmetric tensors as contiguous rows.

    Args:
        A: (n, d, d) or (d, d) array, d = 2 or 3 (symmetric; only the upper
            triangle is read).

    Returns:
        (m, n) C-contiguous float64 array, rows in the order of ``SYM_COMPONENTS``
        (2-D: A11, A22, A12; 3-D: A11, A22, A33, A23, A13, A12).
    """
    A = np.asarray(A, dtype=float)
    if A.ndim == 2:
        A = A[None]
    d = _check_square(A, "A")
    a = np.empty((len(SYM_COMPONENTS[d]), A.shape[0]))
    for c, (i, j) in enumerate(SYM_COMPONENTS[d]):
        a[c] = A[:, i, j]
    return a


def unpack_fabric(a: np.ndarray, d: int) -> np.ndarray:
    """Inverse of :func:`pack_fabric`: (m, n) components to an (n, d, d) array."""
    a = np.asarray(a, dtype=float)
    if d not in SYM_COMPONENTS or a.ndim != 2 or a.shape[0] != len(SYM_COMPONENTS[d]):
        raise FabricError(f"unpack_fabric: components of shape {a.shape} do not fit d = {d}")
    A = np.empty((a.shape[1], d, d))
    for c, (i, j) in enumerate(SYM_COMPONENTS[d]):
        A[:, i, j] = a[c]
        A[:, j, i] = a[c]
    return A


def _check_square(T: np.ndarray, name: str) -> int:
    if T.ndim != 3 or T.shape[1] != T.shape[2] or T.shape[1] not in (2, 3):
        raise FabricError(f"{name} has shape {T.shape}; expected (n, d, d) or (d, d) with d = 2 or 3")
    return T.shape[1]


def _as_batch(A: ArrayLike, L: ArrayLike) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Validate and broadcast A and L to (n, d, d) / (nL, d, d), nL in {1, n}."""
    A = np.asarray(A, dtype=float)
    L = np.asarray(L, dtype=float)
    single = A.ndim == 2 and L.ndim == 2
    A3 = A[None] if A.ndim == 2 else A
    L3 = L[None] if L.ndim == 2 else L
    d = _check_square(A3, "A")
    if _check_square(L3, "L") != d:
        raise FabricError(f"A is {d}x{d} but L is {L3.shape[1]}x{L3.shape[2]}")
    if A3.shape[0] != L3.shape[0]:
        if A3.shape[0] == 1:
            A3 = np.broadcast_to(A3, L3.shape)
        elif L3.shape[0] != 1:
            raise FabricError(
                f"A holds {A3.shape[0]} points but L holds {L3.shape[0]}; give one L per "
                "point or a single (d, d) L for all"
            )
    return A3, L3, d, single
