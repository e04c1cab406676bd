"""Experiments built on single runs: the shear-rate sweep (sweep), its table and figures
(analyze), the start-up check against theory (startup) and the linear stability of the sheared
SPH lattice (stability).

Command line: python -m parsph sweep|analyze|startup|stability|channel|cylinder|profile ... (./run shear is the
sweep).
"""
