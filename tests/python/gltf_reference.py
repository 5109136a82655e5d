"""An independent glTF 2.0 evaluator for the tests (issue 45): json, struct,
base64 and NumPy, sharing no code with atracer's loader. It gives the
world-space triangles of the default scene at time t: node TRS animation
(LINEAR with slerp, STEP, CUBICSPLINE), morph targets with animated weights,
and linear blend skinning. Enough of the spec for the tests' files; not a
general loader (no sparse accessors, strips or fans)."""
import base64
import json
import pathlib
import struct

import numpy as np

COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


def load(path):
    """(document, buffers) of a .gltf or .glb file."""
    path = pathlib.Path(path)
    data = path.read_bytes()
    bin_chunk = None
    if data[:4] == b"glTF":
        json_len = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20:20 + json_len])
        at = 20 + json_len
        if at + 8 <= len(data):
            bin_len = struct.unpack_from("<I", data, at)[0]
            bin_chunk = data[at + 8:at + 8 + bin_len]
    else:
        doc = json.loads(data)
    buffers = []
    for b in doc.get("buffers", []):
        uri = b.get("uri")
        if uri is None:
            buffers.append(bin_chunk)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            buffers.append((path.parent / uri).read_bytes())
    return doc, buffers


def accessor(doc, buffers, index):
    """Accessor `index` as a float64 array (count, components), normalized integers decoded."""
    a = doc["accessors"][index]
    n = COMPONENTS[a["type"]]
    dtype = np.dtype(DTYPES[a["componentType"]])
    view = doc["bufferViews"][a["bufferView"]]
    buf = buffers[view["buffer"]]
    start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
    stride = view.get("byteStride", n * dtype.itemsize)
    out = np.empty((a["count"], n), dtype=np.float64)
    for i in range(a["count"]):
        out[i] = np.frombuffer(buf, dtype=dtype, count=n, offset=start + i * stride)
    if a.get("normalized") and a["componentType"] in NORMALIZE:
        out = np.maximum(out / NORMALIZE[a["componentType"]], -1.0)
    return out


def quat_matrix(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def slerp(a, b, u):
    d = np.dot(a, b)
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + u * (b - a)
    else:
        th = np.arccos(d)
        q = (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)
    return q / np.linalg.norm(q)


def sample(times, values, interpolation, path, t):
    """A channel's value at time t (values: keys x width, cubic keys as in-tangent, value, out-tangent)."""
    k = len(times)
    if interpolation == "CUBICSPLINE":
        values = values.reshape(k, 3, -1)
        at = lambda i: values[i, 1]
    else:
        values = values.reshape(k, -1)
        at = lambda i: values[i]
    if t <= times[0]:
        return at(0)
    if t >= times[-1]:
        return at(k - 1)
    i = int(np.searchsorted(times, t, side="right")) - 1
    td = times[i + 1] - times[i]
    u = (t - times[i]) / td
    if interpolation == "STEP":
        return at(i)
    if interpolation == "CUBICSPLINE":
        p0, m0, m1, p1 = values[i, 1], values[i, 2] * td, values[i + 1, 0] * td, values[i + 1, 1]
        v = (2 * u**3 - 3 * u**2 + 1) * p0 + (u**3 - 2 * u**2 + u) * m0 + (-2 * u**3 + 3 * u**2) * p1 + (u**3 - u**2) * m1
        return v / np.linalg.norm(v) if path == "rotation" else v
    if path == "rotation":
        return slerp(at(i), at(i + 1), u)
    return (1 - u) * at(i) + u * at(i + 1)


def world_triangles(path, t):
    """The default scene's triangles at time t: (vertices (N, 3), indices (M, 3))."""
    doc, buffers = load(path)
    nodes = doc["nodes"]
    trs = []
    for n in nodes:
        trs.append({"translation": np.array(n.get("translation", [0, 0, 0]), float),
                    "rotation": np.array(n.get("rotation", [0, 0, 0, 1]), float),
                    "scale": np.array(n.get("scale", [1, 1, 1]), float),
                    "weights": None if "weights" not in n else np.array(n["weights"], float)})
    for anim in doc.get("animations", []):
        for ch in anim["channels"]:
            s = anim["samplers"][ch["sampler"]]
            times = accessor(doc, buffers, s["input"])[:, 0]
            values = accessor(doc, buffers, s["output"])
            tgt = ch["target"]
            trs[tgt["node"]][tgt["path"]] = sample(times, values.reshape(-1), s.get("interpolation", "LINEAR"), tgt["path"], t)

    def local(i):
        n = nodes[i]
        if "matrix" in n:
            return np.array(n["matrix"], float).reshape(4, 4).T
        m = np.eye(4)
        m[:3, :3] = quat_matrix(trs[i]["rotation"]) @ np.diag(trs[i]["scale"])
        m[:3, 3] = trs[i]["translation"]
        return m

    world = [None] * len(nodes)
    order = []

    def walk(i, parent):
        world[i] = parent @ local(i)
        order.append(i)
        for c in nodes[i].get("children", []):
            walk(c, world[i])

    scene = doc.get("scene", 0)
    for r in doc["scenes"][scene]["nodes"]:
        walk(r, np.eye(4))
    verts, tris = [], []
    for i in order:
        n = nodes[i]
        if "mesh" not in n:
            continue
        mesh = doc["meshes"][n["mesh"]]
        for prim in mesh["primitives"]:
            if prim.get("mode", 4) != 4:
                continue
            p = accessor(doc, buffers, prim["attributes"]["POSITION"])
            weights = trs[i]["weights"] if trs[i]["weights"] is not None else np.array(mesh.get("weights", [0] * len(prim.get("targets", []))), float)
            for k, target in enumerate(prim.get("targets", [])):
                if "POSITION" in target:
                    p = p + weights[k] * accessor(doc, buffers, target["POSITION"])
            ph = np.hstack([p, np.ones((len(p), 1))])
            if "skin" in n:
                skin = doc["skins"][n["skin"]]
                ibm = (accessor(doc, buffers, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
                       if "inverseBindMatrices" in skin else np.tile(np.eye(4), (len(skin["joints"]), 1, 1)))
                joint_m = np.array([world[j] @ ibm[k] for k, j in enumerate(skin["joints"])])
                out = np.zeros_like(ph)
                total = np.zeros(len(p))
                for s in range(2):
                    if f"JOINTS_{s}" not in prim["attributes"]:
                        continue
                    js = accessor(doc, buffers, prim["attributes"][f"JOINTS_{s}"]).astype(int)
                    ws = accessor(doc, buffers, prim["attributes"][f"WEIGHTS_{s}"])
                    for c in range(4):
                        m = joint_m[js[:, c]]
                        out += ws[:, c:c + 1] * np.einsum("vij,vj->vi", m, ph)
                        total += ws[:, c]
                world_p = out[:, :3] / total[:, None]
            else:
                world_p = (ph @ world[i].T)[:, :3]
            idx = (accessor(doc, buffers, prim["indices"]).astype(np.int64).reshape(-1, 3)
                   if "indices" in prim else np.arange(len(p)).reshape(-1, 3))
            tris.append(idx + sum(len(v) for v in verts))
            verts.append(world_p)
    return np.vstack(verts), np.vstack(tris)
