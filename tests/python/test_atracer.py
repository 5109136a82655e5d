"""The Python module against brute force, against an independent NumPy
Moeller-Trumbore, through refit and save/load, and with bad arguments.
Run with PYTHONPATH set to the build's python folder or an install prefix's
lib/python3/dist-packages (ctest does: Python.pytest)."""
import os
import pathlib

import numpy as np
import pytest

import atracer

SHARED = pathlib.Path(os.environ.get("ATRACER_SHARED_SCENES", pathlib.Path(__file__).resolve().parents[3] / "shared" / "scenes"))
OURS = [s for s in atracer.structures() if not s.startswith("embree")]
SAVEABLE = OURS  # every structure but Embree's


def soup(n, seed):
    """n random triangles in the unit cube, about 0.1 across, as (vertices, indices)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 1, (n, 1, 3))
    v = (centres + rng.uniform(-0.05, 0.05, (n, 3, 3))).reshape(-1, 3).astype(np.float32)
    return v, np.arange(3 * n, dtype=np.uint32).reshape(n, 3)


def rays_at(vertices, indices, n, seed):
    """Half aimed at random points inside random triangles, half in random directions."""
    rng = np.random.default_rng(seed)
    o = rng.uniform(-0.5, 1.5, (n, 3)).astype(np.float32)
    tri = vertices[indices[rng.integers(0, len(indices), n)]]
    a, b = rng.uniform(0, 1, (2, n, 1))
    flip = (a + b) > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    target = tri[:, 0] + a * (tri[:, 1] - tri[:, 0]) + b * (tri[:, 2] - tri[:, 0])
    d = np.where(np.arange(n)[:, None] % 2 == 0, target - o, rng.uniform(-1, 1, (n, 3))).astype(np.float32)
    return o, d


def numpy_moller_trumbore(vertices, indices, o, d):
    """Closest t per ray and the triangle, in float64: an implementation that shares nothing with atracer's."""
    p0, p1, p2 = (vertices[indices[:, k]].astype(np.float64) for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    best_t = np.full(len(o), np.inf)
    best_prim = np.full(len(o), 0xFFFFFFFF, dtype=np.uint64)
    margin = np.zeros(len(o))  # how far the winning hit is inside its triangle (barycentric)
    for start in range(0, len(o), 256):
        oo = o[start:start + 256, None, :].astype(np.float64)
        dd = d[start:start + 256, None, :].astype(np.float64)
        pv = np.cross(dd, e2[None])
        det = np.einsum("rtk,tk->rt", pv, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = oo - p0[None]
            u = np.einsum("rtk,rtk->rt", tv, pv) * inv
            qv = np.cross(tv, e1[None])
            v = np.einsum("rtk,rtk->rt", dd, qv) * inv
            t = np.einsum("tk,rtk->rt", e2, qv) * inv
        ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        rows = np.arange(len(k))
        best_t[start:start + 256] = t[rows, k]
        best_prim[start:start + 256] = np.where(np.isfinite(t[rows, k]), k, 0xFFFFFFFF)
        margin[start:start + 256] = np.minimum(np.minimum(u[rows, k], v[rows, k]), 1 - u[rows, k] - v[rows, k])
    return best_t, best_prim, margin


def assert_refit_agrees_with_brute(s, v, i, o, d, seed):
    """Refits s to the vertices moved by up to 0.02 (seeded), then checks its hits against brute force there."""
    moved = (v + np.random.default_rng(seed).uniform(-0.02, 0.02, v.shape)).astype(np.float32)
    s.refit(moved)
    want = atracer.Structure("brute", moved, i).intersect(o, d)
    got = s.intersect(o, d)
    hit = np.isfinite(want["t"])
    assert np.array_equal(np.isfinite(got["t"]), hit)
    np.testing.assert_allclose(got["t"][hit], want["t"][hit], rtol=1e-5)


@pytest.fixture(scope="module")
def scene():
    v, i = soup(1500, 3)
    o, d = rays_at(v, i, 3000, 4)
    return v, i, o, d


@pytest.fixture(scope="module")
def brute(scene):
    v, i, o, d = scene
    return atracer.Structure("brute", v, i).intersect(o, d)


def test_structures_lists_every_structure():
    names = atracer.structures()
    for s in ["brute", "bvh", "sbvh", "bvh8", "bih", "sbih", "sbih2", "kdtree"]:
        assert s in names
    assert atracer.__version__.count(".") == 2


def test_brute_agrees_with_numpy_moller_trumbore(scene, brute):
    v, i, o, d = scene
    t, prim, margin = numpy_moller_trumbore(v, i, o, d)
    assert 0.3 < np.isfinite(t).mean() < 0.9, "the rays must both hit and miss"
    # Rays that graze an edge (within 1e-5 in barycentrics) may go either way in float32.
    clear = margin > 1e-5
    clear |= ~np.isfinite(t)
    both = clear & np.isfinite(t)
    assert np.array_equal(np.isfinite(brute["t"])[clear], np.isfinite(t)[clear])
    same = both & (brute["prim"] == prim)
    assert same.sum() > 0.999 * both.sum()  # the rest: two triangles of the soup within float32 of each other
    # float32 against float64: the error grows at grazing angles, so a few rays get 1e-3.
    np.testing.assert_allclose(brute["t"][same], t[same], rtol=1e-3)
    assert (np.abs(brute["t"][same] - t[same]) <= 1e-5 * t[same]).mean() > 0.995
    assert clear.mean() > 0.99


@pytest.mark.parametrize("name", atracer.structures())
def test_every_structure_agrees_with_brute(scene, brute, name):
    v, i, o, d = scene
    s = atracer.Structure(name, v, i)
    h = s.intersect(o, d)
    assert set(h) == {"t", "prim", "u", "v"}
    assert h["t"].dtype == np.float32 and h["prim"].dtype == np.uint32 and h["t"].shape == (len(o),)
    hit = np.isfinite(brute["t"])
    assert np.array_equal(np.isfinite(h["t"]), hit)
    rtol = 1e-3 if name.startswith("embree") else 1e-5  # Embree's own triangle test: grazing rays differ more
    np.testing.assert_allclose(h["t"][hit], brute["t"][hit], rtol=rtol)
    assert (h["prim"][hit] == brute["prim"][hit]).mean() > 0.995  # the rest are ties on shared edges
    assert np.all(h["prim"][~hit] == 0xFFFFFFFF) and np.all(np.isinf(h["t"][~hit]))
    # Any hit: everything before the closest hit is free, and the whole ray is blocked.
    occ = s.occluded(o, d)
    assert occ.dtype == np.bool_ and np.array_equal(occ, hit)
    half = np.where(hit, 0.5 * brute["t"], 1.0).astype(np.float32)
    blocked_half = atracer.Structure("brute", v, i).occluded(o, d, tmax=half)
    assert np.array_equal(s.occluded(o, d, tmax=half), blocked_half)
    # Per-ray tmin past the hit: the hit is gone or farther.
    later = s.intersect(o, d, tmin=np.where(hit, brute["t"] * 1.001, 0).astype(np.float32))
    assert np.all(~np.isfinite(later["t"][hit]) | (later["t"][hit] > brute["t"][hit]))


@pytest.mark.parametrize("name", OURS)
def test_every_structure_agrees_with_numpy(scene, name):
    v, i, o, d = scene
    t, prim, margin = numpy_moller_trumbore(v, i, o, d)
    h = atracer.Structure(name, v, i, bins=16, max_leaf=4).intersect(o, d)
    clear = (margin > 1e-5) & np.isfinite(t)
    same = clear & (h["prim"] == prim)
    assert same.sum() > 0.999 * clear.sum()
    np.testing.assert_allclose(h["t"][same], t[same], rtol=1e-3)
    assert (np.abs(h["t"][same] - t[same]) <= 1e-5 * t[same]).mean() > 0.995


@pytest.mark.parametrize("split", ["thesis", "optimal", "interval", "visit"])
@pytest.mark.parametrize("leaf_layout", ["copy", "index"])
@pytest.mark.parametrize("name", ["sbih", "sbih2", "sbih2x8"])
def test_split_rules_and_leaf_layouts_agree_with_brute_built_and_refitted(scene, brute, name, split, leaf_layout):
    v, i, o, d = scene
    s = atracer.Structure(name, v, i, split=split, leaf_layout=leaf_layout)
    h = s.intersect(o, d)
    hit = np.isfinite(brute["t"])
    assert np.array_equal(np.isfinite(h["t"]), hit)
    np.testing.assert_allclose(h["t"][hit], brute["t"][hit], rtol=1e-5)
    # The index layout keeps ids only: no triangle copies.
    assert (s.memory()["triangle_bytes"] == 0) == (leaf_layout == "index")
    assert_refit_agrees_with_brute(s, v, i, o, d, seed=10)


@pytest.mark.parametrize("name", ["bvh", "bvh8", "sbvh"])
def test_quality_high_agrees_with_brute_built_and_refitted(scene, brute, name):
    v, i, o, d = scene
    s = atracer.Structure(name, v, i, quality="high")
    h = s.intersect(o, d)
    hit = np.isfinite(brute["t"])
    assert np.array_equal(np.isfinite(h["t"]), hit)
    np.testing.assert_allclose(h["t"][hit], brute["t"][hit], rtol=1e-5)
    # The split BVH's tree is another than the binned SAH's.
    assert s.describe() != atracer.Structure(name, v, i).describe()
    # auto, for one mesh, is medium.
    assert atracer.Structure(name, v, i, quality="auto").describe() == atracer.Structure(name, v, i, quality="medium").describe()
    assert_refit_agrees_with_brute(s, v, i, o, d, seed=11)


def test_split_rule_reaches_the_builder_and_visit_is_the_default(scene):
    v, i, o, d = scene
    tree = {r: atracer.Structure("sbih2", v, i, split=r).describe() for r in ["thesis", "visit"]}
    assert tree["thesis"] != tree["visit"]  # on this soup: 83 against 96 nodes
    assert atracer.Structure("sbih2", v, i).describe() == tree["visit"]


def test_threads_do_not_change_the_answers(scene):
    v, i, o, d = scene
    one = atracer.Structure("sbvh", v, i, threads=1).intersect(o, d)
    two = atracer.Structure("sbvh", v, i, threads=2).intersect(o, d)
    for k in one:
        assert np.array_equal(one[k], two[k])


@pytest.mark.parametrize("name", OURS)
def test_refit_matches_brute_on_moved_vertices(scene, name):
    v, i, o, d = scene
    assert_refit_agrees_with_brute(atracer.Structure(name, v, i), v, i, o, d, seed=9)


@pytest.mark.parametrize("name", SAVEABLE)
def test_save_and_load_give_identical_hits(scene, tmp_path, name):
    v, i, o, d = scene
    for watertight in (False, True):
        s = atracer.Structure(name, v, i, watertight=watertight)
        path = str(tmp_path / f"{name}-{watertight}.ats")
        s.save(path)
        back = atracer.Structure.load(path, v, i)
        assert back.name == name and back.memory() == s.memory()
        a, b = s.intersect(o, d), back.intersect(o, d)
        for k in a:
            assert np.array_equal(a[k], b[k]), k
        assert np.array_equal(s.occluded(o, d), back.occluded(o, d))
    moved = v.copy()
    moved[0, 0] += 0.01
    with pytest.raises(ValueError, match="different scene"):
        atracer.Structure.load(path, moved, i)
    with pytest.raises(ValueError, match="1500 triangles"):
        atracer.Structure.load(path, v, i[:-1])
    data = pathlib.Path(path).read_bytes()
    cut = tmp_path / "cut.ats"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(atracer.Error, match="truncated"):
        atracer.Structure.load(str(cut), v, i)
    flipped = bytearray(data)
    flipped[200] ^= 0xFF
    bad = tmp_path / "bad.ats"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match="corrupt"):
        atracer.Structure.load(str(bad), v, i)


@pytest.mark.skipif("embree" not in atracer.structures(), reason="this build has no Embree")
def test_embree_cannot_be_saved(scene, tmp_path):
    v, i, _, _ = scene
    with pytest.raises(ValueError, match="cannot be saved"):
        atracer.Structure("embree", v, i).save(str(tmp_path / "e.ats"))


def test_array_likes_are_accepted():
    s = atracer.Structure("bvh", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    h = s.intersect([[0.2, 0.2, 1.0]], [[0, 0, -1]])
    assert h["t"][0] == pytest.approx(1.0) and h["prim"][0] == 0
    assert h["u"][0] == pytest.approx(0.2) and h["v"][0] == pytest.approx(0.2)
    assert s.intersect(np.zeros((0, 3)), np.zeros((0, 3)))["t"].shape == (0,)
    # float64 and int64 inputs are converted.
    s64 = atracer.Structure("sbih2", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float64), np.array([[0, 1, 2]], np.int64))
    assert s64.occluded(np.array([[0.2, 0.2, 1.0]]), np.array([[0.0, 0.0, -1.0]]))[0]


def test_bad_arguments_raise_value_error(scene):
    v, i, o, d = scene
    s = atracer.Structure("bvh", v, i)
    cases = [
        (lambda: atracer.Structure("octree", v, i), "unknown structure 'octree'"),
        (lambda: atracer.Structure("bvh", v[:, :2], i), r"vertices must have shape \(N, 3\), got \(4500, 2\)"),
        (lambda: atracer.Structure("bvh", v, i[:, :2]), r"indices must have shape \(M, 3\)"),
        (lambda: atracer.Structure("bvh", v, i.astype(np.float32)), "indices must be integers"),
        (lambda: atracer.Structure("bvh", v.astype(np.complex64), i), "real numbers"),
        (lambda: atracer.Structure("bvh", [["a", "b", "c"]], [[0, 0, 0]]), "real numbers"),
        (lambda: atracer.Structure("bvh", v, i + len(v)), "outside the 4500 vertices"),
        (lambda: atracer.Structure("bvh", v, -np.ones((2, 3), np.int64)), "is -1"),
        (lambda: atracer.Structure("bvh", v, np.full((1, 3), 2**40, np.uint64)), "outside"),
        (lambda: atracer.Structure("bvh", v, [[0, 1]] * 3), "indices must have shape"),
        (lambda: atracer.Structure("bvh", v, i, bins=1), "bins must be in"),
        (lambda: atracer.Structure("bvh", v, i, max_leaf=0), "max_leaf must be in"),
        (lambda: atracer.Structure("bvh", v, i, threads=-1), "threads"),
        (lambda: atracer.Structure("bvh", [[1, 2, 3], [4, 5]], i), "array-like"),
        (lambda: atracer.Structure("bvh", np.full((3, 3), np.nan, np.float32), [[0, 1, 2]]), "not finite"),
        (lambda: s.intersect(o, d[:-1]), "differ in length"),
        (lambda: s.intersect(o[:, :2], d[:, :2]), "origins must have shape"),
        (lambda: s.intersect(o, d, tmin=np.zeros(5)), r"tmin must be a number or have shape \(3000,\)"),
        (lambda: s.occluded(o, d, tmax="far"), "tmax must hold real numbers"),
        (lambda: s.intersect(o, d, tmin=[[0.0]]), "tmin must be a number"),
        (lambda: s.intersect(o, np.array([["a", "b", "c"]] * len(o))), "directions must hold real numbers"),
        (lambda: s.intersect(o, None), "directions"),
        (lambda: s.refit(v[:-3]), "refit needs 4500 vertices"),
        (lambda: atracer.load_scene("no-such-scene.obj"), "no-such-scene.obj"),
        (lambda: atracer.load_scene("marbles", frame=10**6), "frame 1000000 does not exist"),
        (lambda: atracer.load_scene("marbles", frame=-1), r"frame must be in \[0, 2147483647\], got -1"),
        (lambda: atracer.load_scene(None), "must be a path"),
        (lambda: atracer.Structure("bvh", v, i, bins=8.5), "bins must be an integer, got 8.5"),
        (lambda: atracer.Structure("bvh", v, i, bins=None), "bins must be an integer"),
        (lambda: atracer.Structure("bvh", v, i, bins=2**40), r"bins must be in \[2, 4096\]"),
        (lambda: atracer.Structure("bvh", v, i, threads=2**64), "threads must be in"),
        (lambda: atracer.Structure("bvh", v, i, watertight="no"), "watertight must be True or False"),
        (lambda: atracer.Structure("sbih2", v, i, split="median"), "split must be thesis, optimal, interval, visit, wide or binary, got 'median'"),
        (lambda: atracer.Structure("sbih2", v, i, split=3), "split must be a str"),
        (lambda: atracer.Structure("sbih2", v, i, leaf_layout="ids"), "leaf_layout must be copy or index, got 'ids'"),
        (lambda: atracer.Structure("bvh8", v, i, quality="best"), "quality must be medium, high or auto, got 'best'"),
        (lambda: atracer.Structure(None, v, i), "the structure name must be a str"),
        (lambda: atracer.Structure("embree\0", v, i), "NUL"),
        (lambda: s.save("/tmp/a\0b.ats"), "NUL"),
        (lambda: atracer.render("marbles", width=2**31), "width must be in"),
        (lambda: atracer.render("marbles", width=8.0), "width must be an integer"),
        (lambda: atracer.Structure.__new__(atracer.Structure).memory(), "never built"),
        (lambda: atracer.Structure.__new__(atracer.Structure).intersect(o, d), "never built"),
        (lambda: atracer.Structure.__new__(atracer.Structure).save("/tmp/x.ats"), "never built"),
        (lambda: atracer.render("marbles", mode="xray", width=8, height=8), "xray"),
        (lambda: atracer.render("marbles", width=0), r"width must be in \[1, 16384\], got 0"),
        (lambda: atracer.render("marbles", structure="octree"), "unknown structure"),
    ]
    for k, (fn, message) in enumerate(cases):
        with pytest.raises(ValueError, match=message):
            fn()
            pytest.fail(f"case {k} ({message}) raised nothing")


def test_bool_arguments_take_only_scalars(scene, tmp_path):
    """An array of bools raised RuntimeError (a failed cast), not ValueError (issue 42)."""
    v, i, o, d = scene
    tri_v, tri_i = v[:3], i[:1]
    for bad in [np.array([True, False]), np.array([[True]]), np.zeros(0, bool), 1, 0.0, None, "yes"]:
        with pytest.raises(ValueError, match="watertight must be True or False"):
            atracer.Structure("bvh", tri_v, tri_i, watertight=bad)
        with pytest.raises(ValueError, match="watertight must be True or False"):
            atracer.render("marbles", width=4, height=4, watertight=bad)
    for k, (good, want) in enumerate([(True, 1), (np.bool_(True), 1), (np.bool_(False), 0), (np.array(True), 1)]):
        atracer.Structure("bvh", tri_v, tri_i, watertight=good).save(tmp_path / f"{k}.ats")
        assert (tmp_path / f"{k}.ats").read_bytes()[72] & 1 == want, good  # the header's flags: bit 0 watertight


def test_the_thread_limit_names_the_threads_argument():
    """The message told Python users to "use fewer (-th)", a flag of the command line (issue 42).
    A fresh interpreter (the pool of threads is per process) limits its address space to
    512 MiB more than it holds: 1024 threads' stacks (8 MiB each) do not fit (the build
    or the two chunks of rays start them)."""
    import subprocess
    import sys
    script = """
import re, resource
import numpy as np
import atracer
v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
o = np.tile(np.array([[0.2, 0.2, -1]], np.float32), (2048, 1))
d = np.tile(np.array([[0, 0, 1]], np.float32), (2048, 1))
held = int(re.search(r"VmSize:\\s+(\\d+)", open("/proc/self/status").read()).group(1)) * 1024
resource.setrlimit(resource.RLIMIT_AS, (held + 512 * 2**20, resource.RLIM_INFINITY))
try:
    atracer.Structure("bvh", v, np.array([[0, 1, 2]], np.uint32), threads=1024).intersect(o, d)
    print("no error")
except ValueError as e:
    print(type(e).__name__, e)
"""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=60)
    out = run.stdout + run.stderr
    if "Sanitizer" in out:
        pytest.skip("an address-space limit does not go with a sanitizer")
    assert out.startswith("Error cannot start 1024 threads (started "), out
    assert out.rstrip().endswith("; ask for fewer threads (the threads argument)"), out
    assert "-th" not in out, out


@pytest.mark.parametrize("name", ["kdtree", "sbvh"] + [n for n in atracer.structures() if n == "embree-low"])
def test_refit_while_other_threads_trace(scene, name):
    """Every method releases the GIL: a refit must wait for queries in flight, not tear the structure apart."""
    import threading
    v, i, o, d = scene
    s = atracer.Structure(name, v, i)
    stop = threading.Event()
    errors = []

    def trace():
        while not stop.is_set():
            try:
                h = s.intersect(o[:500], d[:500])
                assert np.all((h["prim"] < len(i)) | (h["prim"] == 0xFFFFFFFF))
            except Exception as e:  # noqa: BLE001 - reported below
                errors.append(e)
                return

    workers = [threading.Thread(target=trace) for _ in range(2)]
    for w in workers:
        w.start()
    for r in range(12):
        s.refit((v * (1 + 0.01 * r)).astype(np.float32))
    stop.set()
    for w in workers:
        w.join()
    assert not errors, errors
    final = (v * 1.11).astype(np.float32)
    want = atracer.Structure("brute", final, i).intersect(o, d)
    got = s.intersect(o, d)
    assert np.array_equal(np.isfinite(got["t"]), np.isfinite(want["t"]))


def test_paths_may_be_pathlike_or_bytes(scene, tmp_path):
    v, i, o, d = scene
    s = atracer.Structure("bih", v, i)
    s.save(tmp_path / "p.ats")
    a = atracer.Structure.load(tmp_path / "p.ats", v, i).intersect(o, d)
    b = atracer.Structure.load(str(tmp_path / "p.ats").encode(), v, i).intersect(o, d)
    assert np.array_equal(a["t"], b["t"]) and np.array_equal(a["t"], s.intersect(o, d)["t"])
    # A file whose structure name is not text still gets a message.
    data = bytearray((tmp_path / "p.ats").read_bytes())
    data[16:20] = b"\xff\xfe\xe0A"
    (tmp_path / "q.ats").write_bytes(bytes(data))
    with pytest.raises(atracer.Error, match="is not a structure's name") as e:
        atracer.Structure.load(tmp_path / "q.ats", v, i)
    assert "q.ats" in str(e.value)


def test_rays_that_cannot_be_traced_are_value_errors_never_silent_misses(scene):
    v, i, _, _ = scene
    s = atracer.Structure("sbvh", v, i)
    o = np.array([[0.5, 0.5, -1], [np.nan, 0, 0], [0.5, 0.5, -1]], np.float32)
    d = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 0]], np.float32)
    for bad, message in ((1, "ray 1: the origin is not finite"), (2, "ray 2: the direction is zero")):
        oo, dd = o.copy(), d.copy()
        oo[1 if bad == 2 else 2] = o[0]
        dd[1 if bad == 2 else 2] = d[0]
        with pytest.raises(ValueError, match=message):
            s.intersect(oo, dd)
        with pytest.raises(ValueError, match=message):
            s.occluded(oo, dd)
    with pytest.raises(ValueError, match="ray 0: tmin is greater than tmax"):
        s.intersect(o[:1], d[:1], tmin=2, tmax=1)


def test_a_negative_tmin_is_a_value_error_not_a_miss():
    # The ray: it hits at t = 5, and tmin = -1e-30 made it a miss (and a shadow ray unoccluded).
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    i = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    s = atracer.Structure("bvh8", v, i)
    o, d = np.array([[0.1, 0.2, 5]], np.float32), np.array([[0, 0, -1]], np.float32)
    with pytest.raises(ValueError, match="tmin is negative"):
        s.intersect(o, d, tmin=-1e-30)
    with pytest.raises(ValueError, match="tmin is negative"):
        s.occluded(o, d, tmin=np.array([-1e-30], np.float32))
    assert s.intersect(o, d)["t"][0] == pytest.approx(5.0)
    assert s.occluded(o, d)[0]


def test_load_scene_and_render():
    v, i = atracer.load_scene("marbles")
    assert v.dtype == np.float32 and v.shape[1] == 3 and i.dtype == np.uint32 and i.shape[1] == 3
    assert i.max() < len(v)
    img = atracer.render("marbles", structure="sbvh", width=40, height=30, threads=1)
    assert img.shape == (30, 40, 3) and img.dtype == np.float32 and np.isfinite(img).all()
    assert img.max() > 0.1, "the marbles are lit"
    again = atracer.render("marbles", structure="bvh", width=40, height=30, threads=2)
    assert np.array_equal(img, again), "the same image for every structure and thread count"
    ao = atracer.render("marbles", width=16, height=16, mode="ao")
    assert ao.shape == (16, 16, 3)


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared scene folder {SHARED} is absent")
def test_a_gltf_file_through_the_module():
    # Khronos BoxAnimated: the inner box rises from y 0.5 to about 3 and sinks back.
    path = str(SHARED / "gltf" / "BoxAnimated.gltf")
    tops = [atracer.load_scene(path, frame=f)[0][:, 1].max() for f in (0, 30, 60, 111)]
    assert tops[0] == pytest.approx(0.5, abs=1e-5)
    assert tops[1] > 2.0 and tops[2] > 2.5 and tops[3] < 1.0, tops
    v, i = atracer.load_scene(path, frame=30)
    assert len(i) == 254 and i.max() < len(v)
    image = atracer.render(path, structure="bvh8", width=24, height=16, threads=1)
    assert image.shape == (16, 24, 3) and image.max() > 0.1


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared scene folder {SHARED} is absent")
def test_shared_bunny_through_the_module():
    v, i = atracer.load_scene("bunny")
    assert len(i) == 69451
    lo, hi = v.min(axis=0), v.max(axis=0)
    rng = np.random.default_rng(5)
    o = rng.uniform(lo - 0.1, hi + 0.1, (4000, 3)).astype(np.float32)
    d = ((lo + hi) / 2 - o + rng.uniform(-0.05, 0.05, (4000, 3))).astype(np.float32)
    want = atracer.Structure("brute", v, i).intersect(o, d)
    for name in ["sbvh", "sbih2", "kdtree"]:
        got = atracer.Structure(name, v, i).intersect(o, d)
        assert np.array_equal(np.isfinite(got["t"]), np.isfinite(want["t"]))
        hit = np.isfinite(want["t"])
        assert hit.mean() > 0.3
        np.testing.assert_allclose(got["t"][hit], want["t"][hit], rtol=1e-5)


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a link to another user needs root")
def test_save_refuses_another_users_folder_link_in_a_sticky_folder(tmp_path):
    # A planted `sticky/d -> precious-folder` of user nobody: save went through it.
    sticky, target = tmp_path / "sticky", tmp_path / "target"
    sticky.mkdir()
    target.mkdir()
    os.chmod(sticky, 0o1777)
    (sticky / "d").symlink_to(target)
    os.lchown(sticky / "d", 65534, 65534)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    s = atracer.Structure("bvh", v, np.array([[0, 1, 2]], np.uint32))
    with pytest.raises(ValueError, match="refusing to follow the symbolic link"):
        s.save(str(sticky / "d" / "p.ats"))
    assert not any(target.iterdir())


def test_integer_arguments_take_only_scalars():
    # np.array([8, 9]) has __index__, which raised TypeError through the module.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    i = np.array([[0, 1, 2]], np.uint32)
    for name in ("bins", "max_leaf", "threads"):
        with pytest.raises(ValueError, match=f"{name} must be an integer"):
            atracer.Structure("bvh", v, i, **{name: np.array([8, 9])})
    with pytest.raises(ValueError, match="spp must be an integer"):
        atracer.render("marbles", width=4, height=4, spp=np.array([1, 2]))
    atracer.Structure("bvh", v, i, bins=np.int64(8), max_leaf=np.array(4))  # NumPy scalars and 0-d arrays are integers
