"""atracer: ray tracing of triangle meshes with the structures of "Data
structures for ray tracing" (BVH, SBVH, BIH, SBIH, SBIH2, kd-tree) and Embree.

    import numpy as np, atracer
    vertices, indices = atracer.load_scene("bunny")
    s = atracer.Structure("sbvh", vertices, indices)
    hits = s.intersect(origins, directions)      # dict of NumPy arrays t, prim, u, v
    blocked = s.occluded(origins, directions)    # bool array

Every error is atracer.Error, a ValueError.
"""
from ._atracer import (Animation, Error, Structure, __version__, load_scene, render,  # noqa: F401
                       structures)

__all__ = ["Animation", "Error", "Structure", "load_scene", "render", "structures", "__version__"]
