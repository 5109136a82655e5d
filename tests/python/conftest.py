"""What the module's tests share: a random triangle soup and rays at it."""
import pytest

from soups import rays_at, soup


@pytest.fixture(scope="module")
def scene():
    v, i = soup(1500, 3)
    o, d = rays_at(v, i, 3000, 4)
    return v, i, o, d
