"""The Python module against brute force, against an independent NumPy
Moeller-Trumbore, through refit and save/load (bad arguments: test_arguments.py).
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
