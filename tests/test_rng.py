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


def test_own_log_and_sincos_match_numpy():
    # the transform's own maths (no libm call, so that its loops vectorise) against numpy's libm
    from numba import njit
    from parsph.kernels import rng

    @njit(error_model="numpy")
    def evaluate(u, log_out, sin_out, cos_out):
        for i in range(u.shape[0]):
            log_out[i] = rng.log_unit(u[i])
            sin_out[i], cos_out[i] = rng.sincos_turn(u[i])

    g = np.random.default_rng(11)
    u = np.concatenate([g.random(200000), 1 - g.random(2000) * 1e-9, g.random(2000) * 1e-15,
                        [2.0 ** -54, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1 - 2.0 ** -53]])
    u = u[(u > 0) & (u < 1)]
    log_u, sin_u, cos_u = np.empty_like(u), np.empty_like(u), np.empty_like(u)
    evaluate(u, log_u, sin_u, cos_u)
    ref = np.log(u)
    assert np.max(np.abs(log_u - ref) / np.spacing(np.abs(ref))) <= 4  # ulp (measured 3 against libm)
    turn = 2 * np.pi * u.astype(np.longdouble)
    assert np.max(np.abs(sin_u - np.sin(turn))) < 1e-15
    assert np.max(np.abs(cos_u - np.cos(turn))) < 1e-15


def test_deviates_are_box_muller_of_the_stream_uniforms():
    # the deviates against the textbook transform written with numpy, from the same uniforms
    from numba import njit
    from parsph.kernels import rng

    @njit
    def uniforms(key, n, out):
        for c in range(n):
            out[c] = rng.uniform_open(key, c)

    key = np.uint64(rng.stream_key(np.uint64(5), np.uint64(9), 123))
    u = np.empty(8)
    uniforms(key, 8, u)
    z = np.empty(8)
    rng.normals(key, z)
    r = np.sqrt(-2 * np.log(u[0::2]))
    expected = np.stack([r * np.cos(2 * np.pi * u[1::2]), r * np.sin(2 * np.pi * u[1::2])], axis=1).ravel()
    assert np.allclose(z, expected, rtol=1e-14, atol=1e-15)
