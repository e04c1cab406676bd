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


@njit(inline="always")
def append_within(x, lo, hi, ghost_rows, skip, xi0, xi1, xi2, dim, r2max, nbr_rows, k):
    """Append the candidates p in [lo, hi) (rows p, or ghost_rows[p] when ghost_rows is not None) that
    lie within r_list of (xi0, xi1, xi2) and are not row skip, in order, at nbr_rows[k:]; returns the new
    k. Without a branch on the distance (accepted or not is unpredictable: a third of the candidates are
    taken): every candidate is written at k and k advances only for an accepted one, so nbr_rows must
    have room for hi - lo entries from k (append_or_count checks). Bitwise the list of the plain loop."""
    for p in range(lo, hi):
        j = p if ghost_rows is None else ghost_rows[p]
        d0 = xi0 - x[j, 0]
        d1 = xi1 - x[j, 1]
        r2 = d0 * d0 + d1 * d1
        if dim == 3:
            d2 = xi2 - x[j, 2]
            r2 += d2 * d2
        nbr_rows[k] = j
        k += 1 if (r2 < r2max and j != skip) else 0
    return k


@njit(inline="always")
def append_or_count(x, lo, hi, ghost_rows, skip, xi0, xi1, xi2, dim, r2max, nbr_rows, k, cap):
    """append_within where nbr_rows has room for every candidate; else (the list is too small) k grows by
    the number of candidates, an upper bound of what they need (counting the accepted ones here made
    the appending loop 2.6x slower, measured). Returns (the new k, whether the list was too small)."""
    if k + (hi - lo) <= cap:
        return append_within(x, lo, hi, ghost_rows, skip, xi0, xi1, xi2, dim, r2max, nbr_rows, k), False
    return k + (hi - lo), True


@njit(inline="always")
def cell_coordinates(c, n_cells, dim):
    """(a, b, e) of flat cell c (row-major, the last axis fastest; in 2D (a, 0, b): e is always the last
    axis)."""
    if dim == 2:
        return c // n_cells[1], 0, c % n_cells[1]
    return c // (n_cells[1] * n_cells[2]), (c // n_cells[2]) % n_cells[1], c % n_cells[2]


@njit(inline="always")
def last_axis_run(a, b, e_lo, e_hi, n_cells, dim):
    """(first cell, one past the last cell) of the cells (a, b, e_lo ... e_hi) clipped to the grid (in 2D
    (a, e_lo ... e_hi): b unused), or an empty run when (a, b) lies outside it. The cells of a run are
    consecutive in the flat index, so the rows of a cell-sorted array in them are one contiguous range."""
    n_last = n_cells[dim - 1]
    lo = max(e_lo, 0)
    hi = min(e_hi, n_last - 1)
    if a < 0 or a >= n_cells[0] or (dim == 3 and (b < 0 or b >= n_cells[1])) or lo > hi:
        return 0, 0
    head = a * n_cells[1] + b if dim == 3 else a
    return head * n_last + lo, head * n_last + hi + 1


@njit(cache=True)
def build_half_list_sorted(x, n_owned, cell_of, owned_start, ghost_start, ghost_rows, n_cells, r_list,
                           nbr_start, nbr_rows, split):
    """Verlet half list with a half stencil; owned rows must be sorted by cell.

    Owned pairs: the rest of row i's own cell (j > i) and the forward half of the neighbour cells, in
    lexicographic order of the cell offset, so each owned pair is visited once. Ghosts (binned apart, only
    near the box faces) are searched in all neighbour cells. Row i lists owned j > i and every ghost within
    r_list (half the candidate checks of a full stencil), its owned entries first: split[i] is its first
    ghost entry (the overlapped step sums [nbr_start[i], split[i]) before the halo arrives). Cells that
    differ in the last axis only are consecutive, so a stencil row's candidates are read as one range
    (in 2D 2 owned and 3 ghost ranges per row in place of 5 and 9 cells: the same entries in the same
    order).
    Returns the number of entries, or, when nbr_rows is too small, -k with k an upper bound of the
    entries needed (append_or_count): a list of k entries has room for them all.
    """
    dim = x.shape[1]
    r2max = r_list * r_list
    cap = nbr_rows.shape[0]
    k = 0
    overflow = False
    for i in range(n_owned):
        nbr_start[i] = k
        ca, cb, ce = cell_coordinates(cell_of[i], n_cells, dim)
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        # owned rows: the rest of i's own cell and the next cell along the last axis, then the forward
        # stencil rows, each e - 1 ... e + 1: leading offset (1) in 2D, (0, 1), (1, -1), (1, 0), (1, 1) in 3D
        _, end = last_axis_run(ca, cb, ce, ce + 1, n_cells, dim)  # starts at i + 1, not at the run's first cell
        k, full = append_or_count(x, i + 1, owned_start[end], None, -1, xi0, xi1, xi2, dim, r2max, nbr_rows, k,
                                  cap)
        overflow |= full
        for lead in range(1 if dim == 2 else 4):
            da = 1 if (dim == 2 or lead > 0) else 0
            db = 1 if lead == 0 else lead - 2
            first, end = last_axis_run(ca + da, cb + db, ce - 1, ce + 1, n_cells, dim)
            k, full = append_or_count(x, owned_start[first], owned_start[end], None, -1, xi0, xi1, xi2, dim,
                                      r2max, nbr_rows, k, cap)
            overflow |= full
        split[i] = k
        # ghost rows in all neighbour cells, the leading offsets in order
        for da in range(-1, 2):
            for db in range(-1 if dim == 3 else 0, 2 if dim == 3 else 1):
                first, end = last_axis_run(ca + da, cb + db, ce - 1, ce + 1, n_cells, dim)
                k, full = append_or_count(x, ghost_start[first], ghost_start[end], ghost_rows, -1, xi0, xi1,
                                          xi2, dim, r2max, nbr_rows, k, cap)
                overflow |= full
    nbr_start[n_owned] = k
    if overflow:
        return -k
    return k


@njit(cache=True)
def build_full_list_sorted(x, n_owned, cell_of, owned_start, ghost_start, ghost_rows, n_cells, r_list,
                           nbr_start, nbr_rows, row_begin=0):
    """Verlet full list (deterministic mode); the inputs are those of build_half_list_sorted.

    Row i lists every other owned row and every ghost row within r_list, found in
    all 3^D neighbour cells (never i itself): each owned pair appears in both
    rows. The entries come in the order of the stencil rows (owned, then ghosts); sort_rows_by_gid puts
    them in the order that makes a gather kernel's sums independent of the storage order.
    Returns the number of entries, or -k as build_half_list_sorted does.
    row_begin > 0: the list of rows [row_begin, n_owned) instead, entry range i - row_begin (the solid
    rows' fluid neighbours: then n_owned is their end, owned_start the fluid's cells and the ghosts
    the fluid ghosts).
    """
    dim = x.shape[1]
    r2max = r_list * r_list
    cap = nbr_rows.shape[0]
    k = 0
    overflow = False
    for i in range(row_begin, n_owned):
        nbr_start[i - row_begin] = k
        ca, cb, ce = cell_coordinates(cell_of[i], n_cells, dim)
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2] if dim == 3 else 0.0
        # per stencil row (the leading offsets in order): its owned rows (contiguous), then its ghosts
        for da in range(-1, 2):
            for db in range(-1 if dim == 3 else 0, 2 if dim == 3 else 1):
                first, end = last_axis_run(ca + da, cb + db, ce - 1, ce + 1, n_cells, dim)
                k, full = append_or_count(x, owned_start[first], owned_start[end], None, i, xi0, xi1, xi2, dim,
                                          r2max, nbr_rows, k, cap)
                overflow |= full
                k, full = append_or_count(x, ghost_start[first], ghost_start[end], ghost_rows, -1, xi0, xi1,
                                          xi2, dim, r2max, nbr_rows, k, cap)
                overflow |= full
    nbr_start[n_owned - row_begin] = k
    if overflow:
        return -k
    return k


@njit(cache=True)
def sort_rows_by_gid(nbr_start, nbr_rows, gid, n_owned):
    """Sort the entries of each row i < n_owned in place by gid[j] ascending (stable).

    Insertion sort on a copy of the keys (rows hold ~20-120 entries). With every
    row in gid order a gather kernel sums row i's terms in an order fixed by the
    particles, not by their storage or by the decomposition. Within a valid box
    (lengths > 2 r_list) a gid appears at most once per row, so there are no ties.
    """
    longest = 0
    for i in range(n_owned):
        m = nbr_start[i + 1] - nbr_start[i]
        if m > longest:
            longest = m
    keys = np.empty(longest, np.int64)
    for i in range(n_owned):
        lo = nbr_start[i]
        m = nbr_start[i + 1] - lo
        for q in range(m):
            keys[q] = gid[nbr_rows[lo + q]]
        for q in range(1, m):
            key = keys[q]
            row = nbr_rows[lo + q]
            p = q - 1
            while p >= 0 and keys[p] > key:
                keys[p + 1] = keys[p]
                nbr_rows[lo + p + 1] = nbr_rows[lo + p]
                p -= 1
            keys[p + 1] = key
            nbr_rows[lo + p + 1] = row
