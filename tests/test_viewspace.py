import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from activehof.geometry.camera import Intrinsics
from activehof.geometry.viewspace import ViewSpace, epsilon_net_count, fit_radius


def test_epsilon_net_formula():
    assert epsilon_net_count(1.0, 0.05) == math.ceil(20 * math.log(20))
    assert epsilon_net_count(1.0, 0.05, c=2.0) == math.ceil(40 * math.log(20))
    assert epsilon_net_count(1.0, 2.0) == 1
    # smaller regions need more samples
    assert epsilon_net_count(1.0, 0.01) > epsilon_net_count(1.0, 0.02)
    with pytest.raises(ValueError):
        epsilon_net_count(1.0, 0.0)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 300), seed=st.integers(0, 1000), radius=st.floats(0.1, 2.0),
       lo=st.floats(0, 40))
def test_samplers_stay_on_the_cap(n, seed, radius, lo):
    space = ViewSpace(center=(0.1, -0.2, 0.05), radius=radius, min_elevation_deg=lo)
    for centers in (space.sample_uniform(n, seed), space.fibonacci(n)):
        assert centers.shape == (n, 3)
        assert space.contains(centers).all()


def test_uniform_sampler_is_uniform_in_area():
    space = ViewSpace(radius=1.0, min_elevation_deg=0.0, max_elevation_deg=90.0)
    z = space.sample_uniform(20000, 0)[:, 2]
    # on a hemisphere, area is uniform in height: each third of [0, 1] holds a third
    counts = np.histogram(z, bins=3, range=(0, 1))[0] / len(z)
    assert np.allclose(counts, 1 / 3, atol=0.02)
    assert np.isclose(space.area, 2 * np.pi, rtol=1e-9)


def test_grid_rings_and_reproducibility():
    space = ViewSpace(radius=0.5)
    grid = space.grid(12, (15, 35, 55, 75))
    assert grid.shape == (48, 3)
    _, el = space.angles(grid)
    assert np.allclose(np.degrees(el).reshape(4, 12), np.array([15, 35, 55, 75])[:, None])
    assert np.array_equal(space.sample_uniform(5, 3), space.sample_uniform(5, 3))


def test_poses_look_at_center():
    space = ViewSpace(center=(0, 0, 0.1), radius=0.6)
    poses = space.poses(space.fibonacci(10))
    to_center = np.array(space.center) - poses[:, :3, 3]
    to_center /= np.linalg.norm(to_center, axis=1, keepdims=True)
    assert np.allclose(poses[:, :3, 2], to_center)


def test_fit_radius_fits_the_bounding_sphere():
    k = Intrinsics.square(128)
    r = fit_radius(0.1, k, margin=1.0)
    assert np.isclose(0.1 / r, np.sin(min(k.half_fov)))


def test_viewspace_rejects_bad_parameters():
    with pytest.raises(ValueError, match="radius"):
        ViewSpace(radius=-1)
    with pytest.raises(ValueError, match="elevation"):
        ViewSpace(min_elevation_deg=60, max_elevation_deg=30)
