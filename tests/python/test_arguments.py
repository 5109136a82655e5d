"""The module's arguments: array-likes and paths it takes, and every bad
argument a ValueError with a message naming it (split from test_atracer.py)."""
import os

import numpy as np
import pytest

import atracer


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
