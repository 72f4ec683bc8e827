"""Procedural layouts and objects: determinism, seed families, object geometry."""

import numpy as np
import pytest

from m2diffuser_ros.data.config import DataConfig, LayoutConfig
from m2diffuser_ros.data.layouts import (
    FAMILIES,
    UNSEEN_SEED_OFFSET,
    family_of,
    generate_layout,
    layout_id,
    layout_seeds,
    parse_layout_id,
)
from m2diffuser_ros.data.objects import CATEGORIES, make_object


def _fingerprint(layout):
    return [(p.owner, p.group, np.round(p.mesh.vertices, 9).tobytes()) for p in layout.parts]


def test_layout_is_deterministic_and_seeds_differ():
    a, b, c = generate_layout(11), generate_layout(11), generate_layout(12)
    assert _fingerprint(a) == _fingerprint(b)
    assert [o.object_id for o in a.objects] == [o.object_id for o in b.objects]
    assert _fingerprint(a) != _fingerprint(c)


def test_layout_has_furniture_supports_and_objects_on_them():
    layout = generate_layout(3)
    assert len(layout.furniture) >= 3 and len(layout.supports) >= 2 and len(layout.objects) >= 5
    W, D, _ = layout.room
    for o in layout.objects:
        sup = layout.support(o.support)
        assert abs(o.pose[2, 3] - sup.center[2]) < 1e-2  # resting on its support
        uv = sup.local_xy(o.pose[:2, 3][None])[0]
        assert (np.abs(uv) <= sup.size / 2 + 1e-6).all()
        assert 0 < o.pose[0, 3] < W and 0 < o.pose[1, 3] < D


def test_seen_and_unseen_seed_ranges_never_overlap():
    cfg = DataConfig().layouts
    assert cfg.seen_layouts >= 100 and cfg.unseen_layouts >= 30
    seen, unseen = layout_seeds("seen", cfg.seen_layouts), layout_seeds("unseen", cfg.unseen_layouts)
    assert not set(seen) & set(unseen)
    assert {family_of(s) for s in seen} == {"seen"} and {family_of(s) for s in unseen} == {"unseen"}
    # even the largest allowed seen family stays below the unseen range
    assert max(layout_seeds("seen", UNSEEN_SEED_OFFSET)) < min(unseen)
    assert parse_layout_id(layout_id(unseen[3])) == unseen[3]
    with pytest.raises(ValueError):
        layout_seeds("other", 3)
    with pytest.raises(ValueError):
        parse_layout_id("seen-1000001")
    assert FAMILIES == ("seen", "unseen")


def test_layout_config_validation():
    with pytest.raises(ValueError, match="sdf_pitch"):
        LayoutConfig(sdf_pitch=0.0)


@pytest.mark.parametrize("category", CATEGORIES)
def test_objects_are_watertight_canonical_and_deterministic(category):
    a, b = make_object(category, 5), make_object(category, 5)
    assert all(p.is_watertight for p in a.parts)
    lo, hi = a.mesh.bounds
    assert abs(lo[2]) < 1e-9 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert 0.01 < a.height < 0.35


def test_at_least_twelve_distinct_categories():
    assert len(set(CATEGORIES)) >= 12
    with pytest.raises(ValueError, match="unknown object category"):
        make_object("chair", 0)
