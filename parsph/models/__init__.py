"""Models: the physics a run is assembled from, each declaring what it needs and provides.

  constitutive.py  constitutive laws of the conformation tensor (Oldroyd-B, FENE-P, Giesekus)
"""
