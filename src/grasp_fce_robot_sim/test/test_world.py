"""World model and scene generator: ranges, reproducibility, stacking, removal."""


import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_robot_sim.world.scene_generator import FAMILIES, generate_batch, load_world_config
from grasp_fce_robot_sim.world.world import CONTACT_TOL


def _berry_bottoms(cl):
    return cl.berry_centres[:, 2] - cl.vertical_half_extent


def test_same_seed_same_world_other_seed_other_world():
    a = generate_batch("mixed", 11, 3)
    b = generate_batch("mixed", 11, 3)
    c = generate_batch("mixed", 12, 3)
    d = generate_batch("mixed", 11, 4)
    assert sorted(a.clusters) == sorted(b.clusters)
    for cid in a.clusters:
        np.testing.assert_array_equal(a.clusters[cid].berry_centres, b.clusters[cid].berry_centres)
        np.testing.assert_array_equal(a.clusters[cid].stalk_a, b.clusters[cid].stalk_a)
    assert a.rests_on_map() == b.rests_on_map()
    first = a.clusters[1].berry_centres
    assert not np.array_equal(first, c.clusters[1].berry_centres)
    assert not np.array_equal(first, d.clusters[1].berry_centres)


@pytest.mark.parametrize("seed", range(6))
def test_batch_ranges_white_rosa(seed):
    w = generate_batch("mixed", seed, 1)
    assert 2 <= len(w) <= 12
    assert w.family == "mixed" and w.seed == seed and w.batch_id == 1
    for cid, cl in w.clusters.items():
        assert cl.id == cid
        n = cl.berry_count
        assert 20 <= n <= 120
        assert cl.berry_centres.shape == (n, 3) and cl.berry_semi_axes.shape == (n, 3)
        assert cl.berry_radii.shape == (n,)
        lengths_mm = 2000 * cl.berry_semi_axes[:, 0]
        assert np.all((lengths_mm >= 18.0 - 1e-9) & (lengths_mm <= 24.0 + 1e-9))
        assert np.all(cl.berry_semi_axes[:, 0] > cl.berry_semi_axes[:, 1])  # oval: long axis first
        # Nothing sinks into the belt (1 mm tolerance for the soft contact spheres).
        assert _berry_bottoms(cl).min() > -1e-3
        assert cl.stalk_a[2] >= cl.stalk_radius - 1e-9
        assert (cl.stalk_e is None) == (not cl.has_node)
        assert 0.0 <= cl.freshness <= 1.0
        # White Rosa berries weigh about 3-7 g each.
        assert 2.5 <= cl.mass_g / n <= 8.0
        assert cl.stalk_radius > 0 and -np.pi <= cl.yaw <= np.pi
        # Orthonormal berry frames.
        RtR = np.einsum("nki,nkj->nij", cl.berry_axes, cl.berry_axes)
        np.testing.assert_allclose(RtR, np.broadcast_to(np.eye(3), RtR.shape), atol=1e-9)


def test_every_family_generates_and_unknown_family_is_refused():
    for fam in FAMILIES:
        w = generate_batch(fam, 5, 2)
        assert len(w) >= 2
    with pytest.raises(ValueError, match="unknown scene family 'nope'"):
        generate_batch("nope", 1, 1)


def test_families_differ_in_their_own_factor_category():
    stalk = [generate_batch("stalk_features", s, 1) for s in range(4)]
    pose = [generate_batch("robot_pose", s, 1) for s in range(4)]
    nodes = [c.has_node for w in stalk for c in w.clusters.values()]
    assert any(nodes) and not all(nodes)
    assert not any(c.has_node for w in pose for c in w.clusters.values())
    # Stalk features: no stacking; position constraints: crowded and stacked.
    assert all(not w.resting_on(cid) for w in stalk for cid in w.clusters)
    crowded = [generate_batch("position_constraints", s, 1) for s in range(4)]
    assert sum(bool(w.resting_on(cid)) for w in crowded for cid in w.clusters) >= 4


def _stacked_pair(max_seed=40):
    for seed in range(max_seed):
        w = generate_batch("position_constraints", seed, 1)
        for cid in w.stacking_order():
            under = w.resting_on(cid)
            if under:
                return w, cid, under
    raise AssertionError("no stacked cluster found")


def test_stacked_clusters_rest_on_their_supports_at_plausible_heights():
    w, top, under = _stacked_pair()
    cl = w.clusters[top]
    # Partly on another: some berries are lifted well off the belt.
    assert _berry_bottoms(cl).max() > 0.02
    # The rests-on relation is symmetric with supported_by_me.
    for u in under:
        assert top in w.supported_by_me(u)
    # Contact: at least one berry sphere touches a support berry sphere, none interpenetrates much.
    scale = w.settle_config.contact_radius_scale
    touching = False
    for u in under:
        lo = w.clusters[u]
        d = np.linalg.norm(cl.berry_centres[:, None, :] - lo.berry_centres[None, :, :], axis=2)
        gap = d - (cl.contact_radii[:, None] + lo.contact_radii[None, :]) * scale
        assert gap.min() > -2e-3
        touching |= bool(gap.min() < CONTACT_TOL + 1e-6)
    assert touching
    # Plausible: a three-layer stack stays well under 0.3 m.
    assert max(c.top_z for c in w.clusters.values()) < 0.3


def test_remove_lets_the_upper_clusters_fall_and_updates_relations():
    w, top, under = _stacked_pair()
    support = sorted(under)[0]
    before = w.clusters[top].berry_centres[:, 2].copy()
    moved = w.remove(support)
    assert top in moved
    assert support not in w.clusters
    after = w.clusters[top].berry_centres[:, 2]
    assert after.mean() < before.mean() - 1e-3
    assert support not in w.resting_on(top)
    # Clusters that did not rest on it (directly or not) stay where they were.
    for cid in w.clusters:
        if cid not in moved:
            assert support not in w.resting_on(cid)


def test_remove_unknown_or_twice_raises_a_clear_key_error():
    w = generate_batch("mixed", 2, 1)
    with pytest.raises(KeyError, match="cluster 99 is not in batch 1"):
        w.remove(99)
    cid = next(iter(w.clusters))
    w.remove(cid)
    with pytest.raises(KeyError, match="already removed"):
        w.remove(cid)
    with pytest.raises(KeyError):
        w.resting_on(cid)


def test_remove_free_cluster_moves_nobody():
    w = generate_batch("robot_pose", 3, 1)
    free = [cid for cid in w.clusters if not w.supported_by_me(cid)]
    assert w.remove(free[0]) == []


def test_world_yaml_loads_and_overrides():
    cfg = load_world_config(find_config("world.yaml", "grasp_fce_robot_sim"))
    assert cfg.area_x == (-0.37, 0.37)
    assert cfg.families["mixed"].n_clusters == (2, 12)
    with pytest.raises(ValueError, match="unknown key 'colour'"):
        load_world_config({"colour": 1})
    with pytest.raises(ValueError, match="family 'mixed': unknown keys"):
        load_world_config({"families": {"mixed": {"bogus": 1}}})
    w = generate_batch("mixed", 1, 1, n_clusters=3, config={"families": {"mixed": {"berries": [30, 30]}}})
    assert len(w) == 3 and all(c.berry_count == 30 for c in w.clusters.values())


@pytest.mark.parametrize("override, message", [
    ({"berries": [200, 10]}, "family 'mixed': berries: low 200 > high 10"),
    ({"n_clusters": [0, 3]}, "family 'mixed': n_clusters: 0 outside"),
    ({"packing": [0.4, 1.5]}, "family 'mixed': packing: 1.5 outside"),
    ({"stack_probability": -0.1}, "family 'mixed': stack_probability: -0.1 outside"),
    ({"freshness": [0.2]}, r"family 'mixed': freshness: expected \[low, high\]"),
    ({"berries": [20.5, 40]}, "family 'mixed': berries: expected integers"),
    ({"stalk_ab_mm": ["a", 3]}, "family 'mixed': stalk_ab_mm: expected numbers"),
])
def test_world_yaml_family_values_are_checked_by_name(override, message):
    with pytest.raises(ValueError, match=message):
        load_world_config({"families": {"mixed": override}})


def _layers(world):
    rests, level = world.rests_on_map(), {}
    for cid in world.stacking_order():
        level[cid] = 1 + max((level[o] for o in rests[cid]), default=0)
    return level


def test_piles_have_at_most_max_stack_level_layers_and_stay_in_the_cameras_view():
    """A cluster's layer is 1 + the highest layer of those it rests on after settling (a cluster
    stacked on a low one but draping over a high one is higher than its base). Before this rule the
    generator counted the chosen base only, and position_constraints piles grew to ten layers and
    0.35 m, partly out of the images. Settled berries and stalk points must also lie inside the belt
    area as seen from the cameras (a high point shows farther out)."""
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    cam = StereoCameraModel.load(find_config("camera.yaml", "grasp_fce_perception"))
    tallest = 0
    for seed in (1, 11):
        for batch in range(1, 6):
            world = generate_batch("position_constraints", seed, batch)
            layers = _layers(world)
            tallest = max(tallest, max(layers.values()))
            for cl in world.clusters.values():
                p = np.vstack([cl.berry_centres, cl.stalk.points])
                for uv in (cam.project_left(p), cam.project_right(p)):
                    assert np.all((uv >= 0) & (uv < [cam.width, cam.height])), (seed, batch, cl.id)
    assert tallest == 3
    two = generate_batch("position_constraints", 11, 1, config={"max_stack_level": 2})
    assert max(_layers(two).values()) <= 2
    with pytest.raises(ValueError, match="camera_height"):
        load_world_config({"camera_height": 0.0})
