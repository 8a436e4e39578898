import re

import pytest

from icwm_mj.scenes.defaults import give_way, navigation
from icwm_mj.scenes.layout import Layout, LayoutError


@pytest.mark.parametrize("layout", [navigation(2), navigation(4), give_way(), give_way(2.0), give_way(bay_side=-1)])
def test_toml_round_trip(layout, tmp_path):
    path = layout.save(tmp_path / "spec.toml")
    again = Layout.load(path)
    assert again == layout
    assert again.hash == layout.hash
    assert not re.search(r"\d\.\d{10,}", path.read_text()), "TOML carries float noise"


def test_hash_distinguishes_layouts():
    assert len({give_way().hash, give_way(2.0).hash, give_way(bay_side=-1).hash, navigation(2).hash}) == 4


def _spec(**changes):
    d = give_way().to_dict()
    d.update(changes)
    return d


@pytest.mark.parametrize("changes, field", [
    ({"colour": "red"}, "colour"),                                      # unknown key
    ({"agent_radius": "big"}, "agent_radius"),                          # wrong type
    ({"n_agents": 2.5}, "n_agents"),
    ({"transition": "teleport"}, "transition"),
    ({"goals": [[2.29, 0.0]]}, "goals"),                                # one goal for two agents
    ({"goals": [[2.29, 0.0], [-2.29, 5.0]]}, "goals[1]"),               # outside the corridor
    ({"goals": [[2.29, 0.0], [0.0, 0.5]]}, None),                       # in the bay: reachable
    ({"goals": [[2.29, 0.0], [0.0, 0.6]]}, "goals[1]"),                 # beyond the bay top (max 0.52)
])
def test_bad_top_level_fields_are_named(changes, field):
    if field is None:
        Layout.from_dict(_spec(**changes))
        return
    with pytest.raises(LayoutError) as err:
        Layout.from_dict(_spec(**changes))
    assert err.value.field == field
    assert repr(field) in str(err.value)


def test_degenerate_overlapping_and_blocking_walls():
    d = _spec()
    d["walls"][0] = {"name": "floor", "lo": [1.0, 0.0], "hi": [1.0, 0.5]}
    with pytest.raises(LayoutError, match=r"walls\[0\]\.hi"):
        Layout.from_dict(d)
    d = _spec()
    d["walls"].append({"name": "dup", "lo": [-1.0, -0.3], "hi": [1.0, -0.21]})   # overlaps the floor
    with pytest.raises(LayoutError) as err:
        Layout.from_dict(d)
    assert err.value.field == f"walls[{len(d['walls']) - 1}]"
    d = _spec()
    d["walls"].append({"name": "block", "lo": [-2.1, -0.2], "hi": [-1.9, 0.2]})  # on agent 0's spawn
    with pytest.raises(LayoutError) as err:
        Layout.from_dict(d)
    assert err.value.field == "spawn[0]"
    d = _spec()
    d["walls"].append({"name": "seal", "lo": [1.0, -0.2], "hi": [1.1, 0.2]})     # cuts the corridor
    with pytest.raises(LayoutError) as err:
        Layout.from_dict(d)
    assert err.value.field == "goals[0]"


def test_wall_keys_and_types_are_checked():
    d = _spec()
    d["walls"][2]["thickness"] = 1
    with pytest.raises(LayoutError, match=r"walls\[2\]\.thickness"):
        Layout.from_dict(d)
    d = _spec()
    d["walls"][1]["lo"] = [0.0]
    with pytest.raises(LayoutError, match=r"walls\[1\]\.lo"):
        Layout.from_dict(d)
    with pytest.raises(LayoutError, match="<toml>"):
        Layout.from_toml("env = ")


def test_reachable_grid_covers_corridor_and_bay():
    lay = give_way()
    xs, ys, reach = lay.reachable_grid(0.02)
    # centres in the corridor have |y| <= 0.2 - 0.16 = 0.04; in the bay up to 0.68 - 0.16 = 0.52
    assert reach[:, (abs(xs) > 0.5)].any(axis=1).nonzero()[0].size > 0
    assert ys[reach.any(axis=1)].max() == pytest.approx(0.51, abs=0.02)
    assert ys[reach[:, abs(xs - 1.5) < 0.011].any(axis=1)].max() <= 0.04 + 1e-9
    xs, ys, reach = navigation(2).reachable_grid(0.05)
    assert reach.sum() == ((abs(xs) <= 1.0 + 1e-9).sum()) * ((abs(ys) <= 1.0 + 1e-9).sum())
