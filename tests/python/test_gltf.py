"""glTF 2.0 through the module (issue 45): atracer.load_scene(path, frame,
fps) gives, at sampled frames, the world-space triangles of an independent
evaluator (gltf_reference.py: json, struct and NumPy): probe rays agree on
hit and distance within 1e-3 of the model's extent. Scenes: a character
generated here (three bones, two joint sets of u16 weights, a morph target
with animated weights, CUBICSPLINE, LINEAR and STEP keys, a rigid
scale-animated part under a scaled parent), as .glb and .gltf, and the
shared Khronos samples (skinned SimpleSkin, node-animated BoxAnimated).
Every structure traces each frame as brute force."""
import base64
import json
import os
import pathlib
import struct

import numpy as np
import pytest

import atracer
import gltf_reference

SHARED = pathlib.Path(os.environ.get("ATRACER_SHARED_SCENES", pathlib.Path(__file__).resolve().parents[3] / "shared" / "scenes"))
OURS = [s for s in atracer.structures() if not s.startswith("embree")]


def write_character(folder, binary):
    """A tube of 24 rings along y (0 to 3) skinned to three bones, with a
    bulge morph target; and a box on a scaled, spinning node. Returns its path."""
    rings, sides = 24, 12
    pos, joints0, weights0, joints1, weights1, bulge = [], [], [], [], [], []
    for r in range(rings):
        y = 3.0 * r / (rings - 1)
        for s in range(sides):
            a = 2 * np.pi * s / sides
            pos.append([0.3 * np.cos(a), y, 0.3 * np.sin(a)])
            bulge.append([0.2 * np.cos(a) * np.sin(np.pi * y / 3), 0, 0.2 * np.sin(a) * np.sin(np.pi * y / 3)])
            # Weights of bones 0, 1, 2 by distance to their centres at y 0.5, 1.5, 2.5; bone 2's in the second set.
            w = np.maximum(0, 1 - np.abs(y - np.array([0.5, 1.5, 2.5])))
            w = w / w.sum()
            joints0.append([0, 1, 0, 0])
            weights0.append([w[0], w[1], 0, 0])
            joints1.append([2, 0, 0, 0])
            weights1.append([w[2], 0, 0, 0])
    idx = []
    for r in range(rings - 1):
        for s in range(sides):
            a, b = r * sides + s, r * sides + (s + 1) % sides
            idx += [a, a + sides, b, b, a + sides, b + sides]
    box = [[x, y, z] for x in (-0.2, 0.2) for y in (-0.2, 0.2) for z in (-0.2, 0.2)]
    box_idx = [0, 1, 3, 0, 3, 2, 4, 6, 7, 4, 7, 5, 0, 4, 5, 0, 5, 1, 2, 3, 7, 2, 7, 6, 0, 2, 6, 0, 6, 4, 1, 5, 7, 1, 7, 3]
    blob, views, accessors = b"", [], []

    def add(data, component, type_, count, normalized=False):
        nonlocal blob
        while len(blob) % 4:
            blob += b"\0"
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        blob += data
        a = {"bufferView": len(views) - 1, "componentType": component, "count": count, "type": type_}
        if normalized:
            a["normalized"] = True
        if type_ == "VEC3" and component == 5126:
            v = np.frombuffer(data, np.float32).reshape(-1, 3)
            a["min"], a["max"] = v.min(0).tolist(), v.max(0).tolist()
        accessors.append(a)
        return len(accessors) - 1

    f32 = lambda v: np.asarray(v, np.float32).tobytes()
    u16n = lambda v: np.round(np.asarray(v) * 65535).astype(np.uint16).tobytes()
    P = add(f32(pos), 5126, "VEC3", len(pos))
    J0 = add(np.asarray(joints0, np.uint8).tobytes(), 5121, "VEC4", len(pos))
    W0 = add(u16n(weights0), 5123, "VEC4", len(pos), normalized=True)
    J1 = add(np.asarray(joints1, np.uint16).tobytes(), 5123, "VEC4", len(pos))
    W1 = add(u16n(weights1), 5123, "VEC4", len(pos), normalized=True)
    B = add(f32(bulge), 5126, "VEC3", len(pos))
    I = add(np.asarray(idx, np.uint32).tobytes(), 5125, "SCALAR", len(idx))
    BP = add(f32(box), 5126, "VEC3", len(box))
    BI = add(np.asarray(box_idx, np.uint16).tobytes(), 5123, "SCALAR", len(box_idx))
    ibm = []
    for y in (0.0, 1.0, 2.0):  # bones at y 0, 1, 2 in the bind pose
        m = np.eye(4)
        m[1, 3] = -y
        ibm += m.T.reshape(-1).tolist()
    IBM = add(f32(ibm), 5126, "MAT4", 3)
    T = add(f32([0, 0.5, 1.0, 1.5, 2.0]), 5126, "SCALAR", 5)

    def q(axis, deg):
        h = np.radians(deg) / 2
        return (np.append(np.asarray(axis) * np.sin(h), np.cos(h))).tolist()

    # Bone 1: CUBICSPLINE about z (in-tangent, value, out-tangent a key).
    cubic = []
    for k, deg in enumerate([0, 30, 60, 20, -10]):
        cubic += [0, 0, 0.1 * k, 0.2] + q([0, 0, 1], deg) + [0, 0, -0.1, 0.1]
    R1 = add(f32(cubic), 5126, "VEC4", 15)
    R2 = add(f32(sum((q([1, 0, 0], d) for d in [0, -40, 10, 50, 0]), [])), 5126, "VEC4", 5)
    S0 = add(f32([0, 0, 0, 0.3, 0, 0, 0.3, 0, 0.2, -0.2, 0, 0.2, 0, 0, 0]), 5126, "VEC3", 5)
    MW = add(f32([0, 0.5, 1.0, 0.25, 0]), 5126, "SCALAR", 5)
    BS = add(f32([1, 1, 1, 1.5, 1.5, 1.5, 0.5, 2, 1, 1, 1, 1, 1, 1, 1]), 5126, "VEC3", 5)
    BR = add(f32(sum((q([0, 1, 0], d) for d in [0, 90, 180, 270, 359]), [])), 5126, "VEC4", 5)
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 4]}],
        "nodes": [
            {"name": "body", "mesh": 0, "skin": 0, "translation": [50, 0, 0]},
            {"name": "hips", "children": [2], "translation": [0, 0, 0]},
            {"name": "spine", "children": [3], "translation": [0, 1, 0]},
            {"name": "head", "translation": [0, 1, 0]},
            {"name": "stand", "scale": [2, 2, 2], "translation": [1.5, 0, 0], "children": [5]},
            {"name": "hat", "mesh": 1, "translation": [0, 0.5, 0]},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": P, "JOINTS_0": J0, "WEIGHTS_0": W0, "JOINTS_1": J1, "WEIGHTS_1": W1},
                                    "indices": I, "targets": [{"POSITION": B}]}], "weights": [0]},
                   {"primitives": [{"attributes": {"POSITION": BP}, "indices": BI}]}],
        "skins": [{"joints": [1, 2, 3], "inverseBindMatrices": IBM}],
        "animations": [{"name": "dance",
                        "samplers": [{"input": T, "output": R1, "interpolation": "CUBICSPLINE"}, {"input": T, "output": R2},
                                     {"input": T, "output": S0, "interpolation": "STEP"}, {"input": T, "output": MW},
                                     {"input": T, "output": BS}, {"input": T, "output": BR}],
                        "channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}},
                                     {"sampler": 1, "target": {"node": 3, "path": "rotation"}},
                                     {"sampler": 2, "target": {"node": 1, "path": "translation"}},
                                     {"sampler": 3, "target": {"node": 0, "path": "weights"}},
                                     {"sampler": 4, "target": {"node": 5, "path": "scale"}},
                                     {"sampler": 5, "target": {"node": 4, "path": "rotation"}}]}],
        "bufferViews": views,
        "accessors": accessors,
    }
    if binary:
        doc["buffers"] = [{"byteLength": len(blob)}]
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        body = blob + b"\0" * (-len(blob) % 4)
        data = b"glTF" + struct.pack("<II", 2, 28 + len(js) + len(body)) + struct.pack("<I", len(js)) + b"JSON" + js
        data += struct.pack("<I", len(body)) + b"BIN\0" + body
        path = folder / "character.glb"
        path.write_bytes(data)
    else:
        doc["buffers"] = [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]
        path = folder / "character.gltf"
        path.write_text(json.dumps(doc))
    return str(path)


def probe(vertices, indices, n, seed):
    """Rays from outside the bounds to random points well inside random triangles."""
    rng = np.random.default_rng(seed)
    lo, hi = vertices.min(0), vertices.max(0)
    extent = float(np.max(hi - lo))
    centre = (lo + hi) / 2
    tri = vertices[indices[rng.integers(0, len(indices), n)]]
    a, b = rng.uniform(0.1, 0.8, (2, n, 1))
    flip = (a + b) > 0.9
    a, b = np.where(flip, 0.9 - a, a), np.where(flip, 0.9 - b, b)
    target = tri[:, 0] + a * (tri[:, 1] - tri[:, 0]) + b * (tri[:, 2] - tri[:, 0])
    d = rng.normal(size=(n, 3))
    o = centre + extent * 1.5 * d / np.linalg.norm(d, axis=1, keepdims=True)
    return o.astype(np.float32), (target - o).astype(np.float32), extent


def frames_of(path, fps):
    """The frame count floor(duration x fps) + 1, from the file's key times (the evaluator's reading)."""
    doc, buffers = gltf_reference.load(path)
    end = 0.0
    for anim in doc.get("animations", []):
        for s in anim["samplers"]:
            end = max(end, float(gltf_reference.accessor(doc, buffers, s["input"]).max()))
    return int(np.floor(end * fps)) + 1


def check_against_reference(path, fps, frames, seed):
    for f in frames:
        v, i = atracer.load_scene(path, frame=f, fps=fps)
        rv, ri = gltf_reference.world_triangles(path, f / fps)
        assert len(i) == len(ri), (path, f)
        rv32, ri32 = rv.astype(np.float32), ri.astype(np.uint32)
        o, d, extent = probe(rv32, ri32, 3000, seed + f)
        want = atracer.Structure("brute", rv32, ri32).intersect(o, d)
        got = atracer.Structure("brute", v, i).intersect(o, d)
        hit = np.isfinite(want["t"])
        assert hit.mean() > 0.95, "rays aimed at the reference's triangles hit them"
        assert np.array_equal(np.isfinite(got["t"]), hit), (path, f)
        dist = np.abs(got["t"][hit] - want["t"][hit]) * np.linalg.norm(d[hit], axis=1)
        assert dist.max() <= 1e-3 * extent, (path, f, dist.max(), extent)
        # Every structure traces this frame as brute force, rays aimed at ours too.
        o2, d2, _ = probe(v, i, 1000, seed + 100 + f)
        o2, d2 = np.vstack([o, o2]), np.vstack([d, d2])
        base = atracer.Structure("brute", v, i).intersect(o2, d2)
        for name in OURS:
            t = atracer.Structure(name, v, i).intersect(o2, d2)["t"]
            assert np.array_equal(np.isfinite(t), np.isfinite(base["t"])), (name, f)
            h = np.isfinite(t)
            np.testing.assert_allclose(t[h], base["t"][h], rtol=1e-5, err_msg=name)


@pytest.mark.parametrize("binary", [True, False])
def test_a_generated_character_matches_an_independent_evaluator(tmp_path, binary):
    path = write_character(tmp_path, binary)
    assert frames_of(path, 24) == 49
    first = atracer.load_scene(path, frame=0, fps=24)
    last_frame = atracer.load_scene(path, frame=48, fps=24)
    assert len(first[1]) == len(last_frame[1]) == 23 * 12 * 2 + 12
    with pytest.raises(ValueError, match="does not exist"):
        atracer.load_scene(path, frame=49, fps=24)
    check_against_reference(path, 24, [0, 5, 13, 24, 31, 48], seed=1)
    # Frame k is at k / fps: frame 12 at 24 fps is frame 6 at 12 fps.
    assert np.array_equal(atracer.load_scene(path, frame=12, fps=24)[0], atracer.load_scene(path, frame=6, fps=12)[0])


def test_glb_and_gltf_of_the_character_load_the_same(tmp_path):
    a, b = write_character(tmp_path, True), write_character(tmp_path, False)
    for f in (0, 17, 40):
        va, ia = atracer.load_scene(a, frame=f)
        vb, ib = atracer.load_scene(b, frame=f)
        assert np.array_equal(va, vb) and np.array_equal(ia, ib)


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared scene folder {SHARED} is absent")
@pytest.mark.parametrize("name", ["SimpleSkin.gltf", "BoxAnimated.gltf"])
def test_the_khronos_samples_match_an_independent_evaluator(name):
    path = str(SHARED / "gltf" / name)
    frames = frames_of(path, 30)
    check_against_reference(path, 30, sorted({0, frames // 3, frames // 2, frames - 1}), seed=7)
