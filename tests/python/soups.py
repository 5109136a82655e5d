"""Random triangle soups and rays at them, for the module's tests (fixed seeds)."""
import numpy as np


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
