"""The particle lattice, the cutoff and the neighbour count: their checks, and suggestions that pass
every one of them (one home for these rules)."""
from __future__ import annotations

import itertools
import math
from decimal import ROUND_CEILING, ROUND_FLOOR, ROUND_HALF_EVEN, Decimal

import numpy as np

from ..errors import ConfigError
from .schema import MAX_PARTICLES

def lattice_shape(n, lengths):
    """Integer lattice n_x * n_y (* n_z) = n with cells as close to cubic as possible, or None."""
    dim = len(lengths)
    vol = math.prod(lengths)
    a = (vol / n) ** (1.0 / dim)
    shape = tuple(max(1, round(L / a)) for L in lengths)
    if math.prod(shape) == n:
        return shape
    return None


def _neighbours(n, volume, rc, dim):
    """Mean number of other particles within rc of a particle at the number density n / volume."""
    ball = math.pi * rc ** 2 if dim == 2 else 4.0 / 3.0 * math.pi * rc ** 3
    return n / volume * ball - 1.0


def _particle_problems(n, lengths, rc, skin, min_neighbours):
    """Names of the rules that the particle count, cutoff (> 0) and skin (>= 0) break, in the order they
    are reported: the one home of these rules, for the checks and for testing suggestions."""
    half = 0.5 * min(lengths)
    found = [name for name, bad in (("cutoff", rc >= half), ("skin", rc + skin >= half)) if bad]
    if not 2 <= n <= MAX_PARTICLES:
        return found + ["count"]
    if lattice_shape(n, lengths) is None:
        found.append("lattice")
    if _neighbours(n, math.prod(lengths), rc, len(lengths)) < min_neighbours:
        found.append("neighbours")
    return found


def _short(x, up, ok, digits=2):
    """A short decimal next to x > 0 (rounded to nearest, else up or down) with `digits` or more significant
    digits that ok() accepts, or None: a value to suggest."""
    if not (math.isfinite(x) and x > 0):
        return None
    d = Decimal(x)
    for k in [k for k in (2, 3, 4, 6, 9, 17) if k >= digits]:
        quantum = Decimal(1).scaleb(d.adjusted() - k + 1)
        for rounding in (ROUND_HALF_EVEN, ROUND_CEILING if up else ROUND_FLOOR):
            v = float(d.quantize(quantum, rounding=rounding))
            if v > 0 and ok(v):
                return v
    return None


def _fmt(v):
    """A suggested number as the user would type it: short, and exact."""
    return f"{v:g}" if float(f"{v:g}") == v else repr(v)


def _nearest_lattice(n, lengths, accept, target):
    """(count, shape) of the lattice (lattice_shape) nearest to n that accept(count) passes, searched from
    the shapes about `target` particles; None if none is found."""
    a = (math.prod(lengths) / target) ** (1.0 / len(lengths))  # the lattice spacing of `target` particles
    for width in (2, 4, 8, 16):
        axes = [range(max(1, math.floor(L / a) - width), math.ceil(L / a) + width + 1) for L in lengths]
        found = {}
        for m in {math.prod(s) for s in itertools.product(*axes)}:
            shape = lattice_shape(m, lengths) if 2 <= m <= MAX_PARTICLES else None
            if shape is not None and accept(m):
                found[m] = shape
        if found:
            m = min(found, key=lambda m: (abs(m - n), -m))
            return m, found[m]
    return None


def _check_particles(n, lengths, rc, skin, min_neighbours):
    """ConfigError for the first of _particle_problems, with suggestions that pass all of them."""
    problems = _particle_problems(n, lengths, rc, skin, min_neighbours)
    if not problems:
        return
    dim, volume, half = len(lengths), math.prod(lengths), 0.5 * min(lengths)

    def passes(m=n, c=rc, s=skin, ignore=()):
        return not set(_particle_problems(m, lengths, c, s, min_neighbours)) - set(ignore)

    def lattice(c=rc, any_count=False):
        """(M, 'M (a AxB lattice)'): the count nearest to n that passes every rule with cutoff c (any_count:
        the nearest lattice), or None."""
        if any_count:
            found = _nearest_lattice(n, lengths, lambda m: True, max(n, 2))
        else:
            # neighbours + 1 grow as n ball/volume: start the search at the count that gives min_neighbours
            need = (min_neighbours + 1) / (_neighbours(1, volume, c, dim) + 1.0)
            if need > MAX_PARTICLES:
                return None
            found = _nearest_lattice(n, lengths, lambda m: passes(m, c), max(n, need, 2))
        return found and (found[0], f"{found[0]} (a {'x'.join(map(str, found[1]))} lattice)")

    def cutoff_for(m):
        """The smallest short cutoff that gives m particles min_neighbours neighbours (and passes), or None."""
        ball = (min_neighbours + 1) * volume / m
        exact = math.sqrt(ball / math.pi) if dim == 2 else (3.0 * ball / (4.0 * math.pi)) ** (1.0 / 3.0)
        return _short(exact, True, lambda c: passes(m, c), digits=3)

    def largest_cutoff(s=skin):  # the largest short cutoff below half - skin, with the particles to go with it
        c = _short(0.99 * (half - s), False, lambda c: passes(c=c, s=s, ignore=("count", "lattice", "neighbours")))
        if c is None or passes(c=c, s=s, ignore=("count", "lattice")):
            return c and f"sph.cutoff = {_fmt(c)}"
        more = lattice(c)
        return more and f"sph.cutoff = {_fmt(c)} and sph.n_particles = {more[1]}"

    first = problems[0]
    alternatives = []
    if first == "cutoff":
        text = f"sph.cutoff = {rc} is not smaller than half the smallest box length ({half})"
        alternatives = [largest_cutoff(), "a larger box"]
    elif first == "skin":
        text = f"sph.cutoff + sph.skin = {rc + skin} must be below half the smallest box length ({half})"
        s = _short(0.99 * (half - rc), False, lambda s: passes(s=s, ignore=("count", "lattice", "neighbours")))
        alternatives = [s and f"sph.skin <= {_fmt(s)}", largest_cutoff()]
    elif first == "count" and n > MAX_PARTICLES:
        text = (f"sph.n_particles = {n}: more particles than any machine can hold (each needs >= 64 bytes); "
                f"at most 2^53 = {MAX_PARTICLES}")
    elif first in ("count", "lattice"):
        text = (f"sph.n_particles = {n}: need at least 2 particles" if first == "count" else
                f"sph.n_particles = {n} does not fill a lattice in a box {list(lengths)}")
        nearest = lattice(any_count=True)  # the lattice nearest to n: often fine as it is
        if nearest and passes(nearest[0]):
            alternatives = [f"n_particles = {nearest[1]}"]
        else:
            c = nearest and cutoff_for(nearest[0])
            more = lattice()
            alternatives = [c and f"n_particles = {nearest[1]} and sph.cutoff >= {_fmt(c)}",
                            more and f"n_particles = {more[1]}"]
    else:  # neighbours
        nb = _neighbours(n, volume, rc, dim)
        text = (f"about {max(nb, 0.0):.1f} neighbours per particle (sph.cutoff = {rc}, {n} particles): need at "
                f"least {min_neighbours}")
        c = cutoff_for(n)
        more = lattice()
        alternatives = [c and f"sph.cutoff >= {_fmt(c)}", more and f"sph.n_particles = {more[1]}"]
        if c is None:
            text += f" (no cutoff below half the box minus the skin, {half - skin:.4g}, gives them)"
    alternatives = [a for a in alternatives if a]
    if not alternatives and first != "count":
        alternatives = ["a lower sph.min_neighbours"]
    raise ConfigError(text + ("; use " + ", or ".join(alternatives) if alternatives else ""))


def max_ranks(lengths, cutoff, skin) -> int:
    """Largest rank count whose y slabs are at least one halo width (rc + skin) thick."""
    return max(1, int(math.floor(lengths[1] / (cutoff + skin) * (1 + 1e-12))))


def lattice_positions(shape, lengths):
    """Cell-centred simple square/cubic lattice, gid order = C order of the index grid."""
    axes = [(np.arange(k) + 0.5) * (L / k) for k, L in zip(shape, lengths)]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def inside_cylinders(x, cylinders, lengths):
    """Which positions x (N, D) lie inside one of the cylinders ((x, y, R), ...) (x periodic)."""
    inside = np.zeros(len(x), bool)
    for cx, cy, R in cylinders:
        dx = x[:, 0] - cx
        dx -= np.round(dx / lengths[0]) * lengths[0]
        inside |= dx * dx + (x[:, 1] - cy) ** 2 < R * R
    return inside
