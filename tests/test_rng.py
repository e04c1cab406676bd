"""Counter-based normal deviates: moments, independence, keying."""
import numpy as np

from parsph.kernels.rng import normals_for


def draw(seed, step, gid, k=4):
    out = np.empty((len(gid), k))
    normals_for(np.uint64(seed), np.uint64(step), np.asarray(gid, np.int64), k, out)
    return out


def test_moments_within_standard_error():
    z = draw(7, 3, np.arange(100000)).ravel()
    n = len(z)
    # standard errors of the sample mean, variance and 4th moment of N(0,1): 1/sqrt(n), sqrt(2/n), sqrt(96/n)
    assert abs(z.mean()) < 4 / np.sqrt(n)
    assert abs(z.var() - 1) < 4 * np.sqrt(2 / n)
    assert abs(np.mean(z ** 4) - 3) < 4 * np.sqrt(96 / n)


def test_keyed_not_stateful():
    gid = np.arange(50)
    a = draw(1, 10, gid)
    b = draw(1, 10, gid[::-1])[::-1]
    assert np.array_equal(a, b)  # order of evaluation does not matter
    assert not np.allclose(draw(1, 11, gid), a)
    assert not np.allclose(draw(2, 10, gid), a)


def test_components_and_steps_uncorrelated():
    z = draw(3, 0, np.arange(50000))
    c = np.corrcoef(z.T)
    off = c[~np.eye(4, dtype=bool)]
    assert np.max(np.abs(off)) < 5 / np.sqrt(50000)
    z2 = draw(3, 1, np.arange(50000))
    assert abs(np.corrcoef(z[:, 0], z2[:, 0])[0, 1]) < 5 / np.sqrt(50000)
