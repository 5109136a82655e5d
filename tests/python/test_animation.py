"""atracer.Animation: the library's animation layer from Python (issue 43).
Its decisions are the command line's, frame by frame; its hits are a fresh
Structure's; a gap, a step back and a wrap each build."""
import csv
import os
import pathlib
import subprocess

import numpy as np
import pytest

import atracer

SHARED = pathlib.Path(os.environ.get("ATRACER_SHARED_SCENES", pathlib.Path(__file__).resolve().parents[3] / "shared" / "scenes"))
BINARY = os.environ.get("ATRACER_BINARY", "")


def rays(n, seed, lo, hi):
    rng = np.random.default_rng(seed)
    o = rng.uniform(lo, hi, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    return o, d


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared scene folder {SHARED} is absent")
@pytest.mark.parametrize("rebuild", ["auto", 4])
def test_the_decisions_are_the_command_lines_frame_by_frame(tmp_path, rebuild):
    assert BINARY, "ctest sets ATRACER_BINARY (tests/CMakeLists.txt)"
    stats = tmp_path / "s.csv"
    # auto by the threshold rule: the default cost rule weighs measured times, which no two runs share.
    rule = ["--rebuild-rule", "threshold"] if rebuild == "auto" else []
    subprocess.run([BINARY, "render", "-scn", "wooddoll", "-res", "8", "8", "--structure", "bvh8", "-fpb", str(rebuild)] +
                   rule + ["-q", "-statsFile", str(stats)], check=True, timeout=300,
                   env={**os.environ, "ATRACER_SCENE_ROOT": str(SHARED)})
    rows = list(csv.DictReader(stats.open()))
    a = atracer.Animation("wooddoll", structure="bvh8", rebuild=rebuild, scene_root=str(SHARED), rule="threshold")
    assert a.frame_count == len(rows) == 29
    builds = 0
    for f, row in enumerate(rows):
        u = a.update(f)
        assert u["rebuilt"] == (row["update"] == "build"), (f, u, row)
        assert u["reason"] == row["rebuild_reason"], (f, u, row)
        assert u["sah_cost"] == pytest.approx(float(row["sah_cost"]), rel=1e-4, abs=1e-4), f
        builds += u["rebuilt"]
    assert 2 <= builds < 29, "the animation needs builds and refits for the comparison to mean something"


def test_hits_are_a_fresh_structures_on_every_frame():
    # Flattened, the animation traces the very triangles of load_scene's frames.
    a = atracer.Animation("marbles", structure="sbih2", rebuild=3, frames=(0, 4), threads=2, flatten=True)
    assert not a.two_level
    assert a.frame is None
    with pytest.raises(ValueError, match="update"):
        a.intersect(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32))
    for f in range(a.frame_count):
        a.update(f)
        assert a.frame == f
        v, i = atracer.load_scene("marbles", frame=f)
        s = atracer.Structure("bvh", v, i)
        o, d = rays(400, f, v.min(0), v.max(0))
        got, want = a.intersect(o, d), s.intersect(o, d)
        assert np.array_equal(got["prim"], want["prim"]), f
        assert np.array_equal(got["t"], want["t"]), f
        assert np.all(got["instance"] == -1), "a soup has no instances"
        assert np.array_equal(a.occluded(o, d, tmax=2.0), s.occluded(o, d, tmax=2.0)), f


# quality="auto" (the default) builds the static meshes with spatial splits.
@pytest.mark.parametrize("quality", ["auto", "medium"])
def test_two_levels_hit_like_the_flattened_scene_and_name_each_hits_instance(quality):
    a = atracer.Animation("marbles", structure="bvh", frames=(0, 3), quality=quality)
    assert a.two_level
    compared = other = 0
    for f in range(a.frame_count):
        a.update(f)
        v, i = atracer.load_scene("marbles", frame=f)
        s = atracer.Structure("brute", v, i)
        o, d = rays(400, f, v.min(0), v.max(0))
        got, want = a.intersect(o, d), s.intersect(o, d)
        same = got["prim"] == want["prim"]
        compared += len(same)
        other += int((~same).sum())
        hit = same & (want["prim"] != 0xFFFFFFFF)
        assert np.allclose(got["t"][hit], want["t"][hit], rtol=1e-4, atol=0), f
        # Instance 0 is the floor and box (10 triangles), k the marble k - 1.
        sphere = (len(i) - 10) // 48
        prim = got["prim"][hit].astype(np.int64)
        assert np.array_equal(got["instance"][hit], np.where(prim < 10, 0, 1 + (prim - 10) // sphere)), f
        assert np.all(got["instance"][got["prim"] == 0xFFFFFFFF] == -1), f
    assert other <= compared // 200, (other, compared)


def test_a_gap_a_step_back_and_a_wrap_build():
    a = atracer.Animation("marbles", rebuild=1000, frames="0:5")
    reasons = [a.update(f)["reason"] for f in (0, 1, 2, 4, 3, 4, 5, 0)]
    assert reasons == ["start", "", "", "gap", "gap", "", "", "gap"]


def test_render_uses_the_structure_it_has():
    a = atracer.Animation("marbles", structure="bvh", rebuild=1000, frames="0:2", flatten=True)
    for f in range(3):
        a.update(f)
    image = a.render(width=24, height=16, threads=1)
    assert image.shape == (16, 24, 3) and image.dtype == np.float32
    assert np.array_equal(image, atracer.render("marbles", structure="bvh", width=24, height=16, frame=2, threads=1))
    # Two levels render the same picture up to the rounding of the instances' transforms.
    b = atracer.Animation("marbles", structure="bvh", rebuild=1000, frames="0:2")
    for f in range(3):
        b.update(f)
    two = b.render(width=24, height=16, threads=1)
    assert (np.abs(two - image) > 1e-3).sum() <= 3, np.abs(two - image).max()


def test_an_animated_mesh_and_bad_arguments():
    a = atracer.Animation("marbles", animate="deform:5:3", rebuild="auto", threshold=1.1)
    assert a.frame_count == 5
    assert a.update(4)["reason"] == "start"
    for kwargs, message in [({"rebuild": "often"}, "rebuild must be"), ({"rebuild": 0}, "rebuild must be in"),
                            ({"frames": "3:1"}, ""), ({"animate": "melt"}, "unknown animation"),
                            ({"structure": "octree"}, "unknown structure"), ({"threshold": 0.5}, "threshold"),
                            ({"rule": "sometimes"}, "rule"), ({"quality": "best"}, "quality must be medium, high or auto")]:
        with pytest.raises(ValueError, match=message):
            atracer.Animation("marbles", **kwargs)
    with pytest.raises(ValueError, match="does not exist"):
        atracer.Animation("marbles", frames="0:1").update(2)


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared scene folder {SHARED} is absent")
def test_the_forest_of_a_billion_triangles_renders_and_names_its_instances(monkeypatch):
    # The catalog's forest stores no soup: 10,000 copies of the dragon.
    a = atracer.Animation("forest", structure="bvh8", frames=(0, 1), scene_root=str(SHARED))
    assert a.two_level
    a.update(1)
    # Rays straight down onto the forest's middle: they hit copies (instances >= 1) or the ground (0).
    n = 64
    xs = np.linspace(-50, 50, n, dtype=np.float32)
    o = np.stack([xs, np.full(n, 100, np.float32), np.zeros(n, np.float32)], axis=1)
    d = np.tile(np.array([[0, -1, 0]], np.float32), (n, 1))
    got = a.intersect(o, d)
    assert np.all(got["prim"] != 0xFFFFFFFF)
    assert np.all((got["instance"] >= 0) & (got["instance"] <= 10000))
    assert (got["instance"] >= 1).sum() > 0 and (got["instance"] == 0).sum() > 0
    image = atracer.render("forest", structure="bvh8", width=24, height=16, threads=1, scene_root=str(SHARED))
    assert image.shape == (16, 24, 3) and image.max() > 0.1
    monkeypatch.setenv("ATRACER_MEMORY_LIMIT", "2G")  # on any machine: a billion triangles as one soup need more
    with pytest.raises(atracer.Error, match="memory"):
        atracer.load_scene("forest", scene_root=str(SHARED))
