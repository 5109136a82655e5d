"""Motion blur through the Python module (issue 47): Structure(..., close=)
and intersect/occluded(..., times=) against an independent NumPy
Moeller-Trumbore on the mesh lerped to each ray's time."""
import numpy as np
import pytest

import atracer

from soups import rays_at, soup
from test_atracer import numpy_moller_trumbore

MOTION = ["bvh8", "brute"] + [s for s in ("embree",) if s in atracer.structures()]


def moved(v, seed):
    """Every triangle of the soup moved by its own random offset (about its size)."""
    rng = np.random.default_rng(seed)
    shift = rng.uniform(-0.08, 0.08, (len(v) // 3, 1, 3))
    return (v.reshape(-1, 3, 3) + shift).reshape(-1, 3).astype(np.float32)


@pytest.mark.parametrize("name", MOTION)
def test_rays_at_times_meet_the_lerped_mesh(name):
    v, idx = soup(600, 3)
    c = moved(v, 4)
    s = atracer.Structure(name, v, idx, close=c)
    assert s.moves
    o, d = rays_at(v, idx, 400, 5)
    times = np.random.default_rng(6).uniform(0, 1, len(o)).astype(np.float32)
    got = s.intersect(o, d, times=times)
    occ = s.occluded(o, d, times=times)
    # The reference: each ray against the mesh lerped (float32, as lerp_point) to its own time.
    for i in range(len(o)):
        t = np.float32(times[i])
        at = (v + (c - v) * t).astype(np.float32)
        want_t, _, margin = numpy_moller_trumbore(at, idx, o[i:i + 1], d[i:i + 1])
        agree = (np.isinf(want_t[0]) and np.isinf(got["t"][i])) or abs(got["t"][i] - want_t[0]) <= 1e-4 * max(1.0, abs(want_t[0]))
        # float32 and float64 may part only for a ray that grazes an edge of its triangle.
        assert agree or margin[0] < 1e-4, (i, got["t"][i], want_t[0])
        assert occ[i] == np.isfinite(got["t"][i])
    assert np.isfinite(got["t"]).sum() > len(o) // 4  # the rays do meet the moving triangles
    # One time for every ray is the same as that time given per ray; times=None is time 0.
    half = s.intersect(o, d, times=0.5)
    assert np.array_equal(half["t"], s.intersect(o, d, times=np.full(len(o), 0.5, np.float32))["t"])
    assert np.array_equal(s.intersect(o, d)["t"], s.intersect(o, d, times=0.0)["t"])


def test_refit_moves_both_ends_and_bad_times_are_errors():
    v, idx = soup(300, 8)
    c = moved(v, 9)
    s = atracer.Structure("bvh8", v, idx, close=c)
    o, d = rays_at(v, idx, 200, 10)
    s.refit(c, v)  # the motion reversed: time t now is time 1 - t before
    ref = atracer.Structure("brute", c, idx, close=v)
    times = np.random.default_rng(11).uniform(0, 1, len(o)).astype(np.float32)
    assert np.array_equal(s.intersect(o, d, times=times)["prim"], ref.intersect(o, d, times=times)["prim"])
    with pytest.raises(ValueError, match=r"ray 3: its time"):
        s.intersect(o, d, times=np.where(np.arange(len(o)) == 3, 1.5, 0.5).astype(np.float32))
    with pytest.raises(ValueError, match="times"):
        s.intersect(o, d, times=np.zeros(5, np.float32))
    static = atracer.Structure("bvh8", v, idx)
    assert not static.moves
    with pytest.raises(ValueError, match="motion-blur structure"):
        static.intersect(o, d, times=0.5)
    with pytest.raises(ValueError, match="no motion blur"):
        atracer.Structure("sbih", v, idx, close=c)
    with pytest.raises(ValueError, match="vertices"):
        atracer.Structure("bvh8", v, idx, close=c[:-3])
    with pytest.raises(ValueError, match="cannot be saved"):
        s.save("/tmp/never.atracer")
