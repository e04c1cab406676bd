"""Numba kernels. Rule: modules here import only numpy, numba and math.

They know nothing of MPI, files or configuration: arguments are arrays,
scalars and preallocated outputs. Rows [0, n_owned) are owned particles,
rows [n_owned, n_total) are ghost copies (periodic / Lees-Edwards images or,
under MPI, neighbour slabs). Pair kernels write owned rows only.
"""
