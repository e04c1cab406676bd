"""Cell lists and Verlet half neighbour lists.

The grid covers [origin, origin + n_cells * cell_size) in every axis; rows
outside are clamped into the edge cells (correct, merely slower). Periodicity
is handled by ghost rows, never here.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def cell_index(x, n_rows, origin, cell_size, n_cells, out):
    """out[i] = flat cell index of row i (row-major, last axis fastest)."""
    dim = x.shape[1]
    for i in range(n_rows):
        flat = 0
        for d in range(dim):
            c = int((x[i, d] - origin[d]) / cell_size[d])
            if c < 0:
                c = 0
            elif c >= n_cells[d]:
                c = n_cells[d] - 1
            flat = flat * n_cells[d] + c
        out[i] = flat


@njit(cache=True)
def bin_rows(cell_of, n_rows, n_cells_total, cell_start, cell_rows):
    """Counting sort of rows by cell: rows of cell c are cell_rows[cell_start[c]:cell_start[c+1]]."""
    cell_start[:] = 0
    for i in range(n_rows):
        cell_start[cell_of[i] + 1] += 1
    for c in range(n_cells_total):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    for i in range(n_rows):
        c = cell_of[i]
        cell_rows[fill[c]] = i
        fill[c] += 1


@njit(cache=True)
def build_half_list(x, n_owned, n_rows, cell_of, cell_start, cell_rows, n_cells,
                    r_list, nbr_start, nbr_rows):
    """Verlet half list for owned rows.

    Row i (owned) lists j within r_list when j is owned with j > i, or j is a
    ghost. Pairs of two owned rows appear once (Newton's third law is applied
    by the pair kernels); pairs with a ghost appear once per owned side.
    Returns the number of entries, or -needed when nbr_rows is too small.
    """
    dim = x.shape[1]
    r2max = r_list * r_list
    cap = nbr_rows.shape[0]
    k = 0
    overflow = False
    cc = np.empty(3, np.int64)
    for i in range(n_owned):
        nbr_start[i] = k
        c = cell_of[i]
        # decompose the flat cell index
        rem = c
        for d in range(dim - 1, -1, -1):
            cc[d] = rem % n_cells[d]
            rem //= n_cells[d]
        lo0 = max(cc[0] - 1, 0)
        hi0 = min(cc[0] + 1, n_cells[0] - 1)
        lo1 = max(cc[1] - 1, 0)
        hi1 = min(cc[1] + 1, n_cells[1] - 1)
        if dim == 3:
            lo2 = max(cc[2] - 1, 0)
            hi2 = min(cc[2] + 1, n_cells[2] - 1)
        else:
            lo2 = 0
            hi2 = 0
        for a in range(lo0, hi0 + 1):
            for b in range(lo1, hi1 + 1):
                for e in range(lo2, hi2 + 1):
                    if dim == 3:
                        cflat = (a * n_cells[1] + b) * n_cells[2] + e
                    else:
                        cflat = a * n_cells[1] + b
                    for p in range(cell_start[cflat], cell_start[cflat + 1]):
                        j = cell_rows[p]
                        if j < n_owned and j <= i:
                            continue
                        r2 = 0.0
                        for d in range(dim):
                            dx = x[i, d] - x[j, d]
                            r2 += dx * dx
                        if r2 < r2max:
                            if k < cap:
                                nbr_rows[k] = j
                            else:
                                overflow = True
                            k += 1
    nbr_start[n_owned] = k
    if overflow:
        return -k
    return k


@njit(cache=True)
def brute_force_pairs(x, n_rows, r_cut):
    """All row pairs (i < j) closer than r_cut, O(n^2): reference for tests."""
    dim = x.shape[1]
    out = []
    for i in range(n_rows):
        for j in range(i + 1, n_rows):
            r2 = 0.0
            for d in range(dim):
                dx = x[i, d] - x[j, d]
                r2 += dx * dx
            if r2 < r_cut * r_cut:
                out.append((i, j))
    return out
