import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from icwm_mj.envs import make, pettingzoo_env
from icwm_mj.scenes.defaults import give_way, two_door
from icwm_mj.scenes.layout import Layout, LayoutError
from icwm_mj.scenes.shifts import SHIFTS, apply_shifts, reflect, rotate, stretch

SEVEN = [(env, name) for env, table in SHIFTS.items() for name in table]
DEFAULT = {"two_door": two_door, "give_way": give_way}


def geometry(lay: Layout) -> dict:
    d = lay.to_dict()
    d.pop("name")
    return d


def test_the_paper_has_seven_shifts():
    assert sorted(SEVEN) == sorted([("two_door", n) for n in ("stretched", "rotated", "mirror", "wrapped",
                                                               "anti_causal")]
                                   + [("give_way", "easy"), ("give_way", "mirror")])


@pytest.mark.parametrize("env,name", SEVEN)
def test_each_shift_builds_loads_passes_the_pettingzoo_api_and_steps(env, name, tmp_path):
    lay = apply_shifts(DEFAULT[env](), [name])
    assert lay.name == name and lay.env == env
    assert lay != DEFAULT[env]()
    path = lay.save(tmp_path / "shifted.toml")
    assert Layout.load(path) == lay
    parallel_api_test(pettingzoo_env(env, layout=path, seed=0), num_cycles=30)
    sim = make(env, layout=lay, batch=4, seed=1)
    rng = np.random.default_rng(0)
    start = sim.positions().copy()
    for _ in range(40):
        r = sim.step(rng.uniform(-1, 1, (4, 2, sim.action_dim)))
    assert np.isfinite(r.state).all() and not np.allclose(sim.positions(), start)


def test_stretched_reaches_coordinates_the_default_cannot():
    base, big = two_door(), apply_shifts(two_door(), ["stretched"])
    top = {}
    for key, lay in (("base", base), ("big", big)):
        xs, ys, reach = lay.reachable_grid(0.025)
        iy, ix = np.nonzero(reach)
        top[key] = (xs[ix].max(), ys[iy].max())
    assert top["base"][1] < 1.41 and top["big"][1] > 2.55              # four rows (1.2 m) more
    assert top["big"][0] > top["base"][0] + 0.29                        # one column more
    sim = make("two_door", layout=big)
    sim.place(0, position=(0.7, 2.5))
    sim.set_heading(0, np.pi / 2)
    for _ in range(10):
        sim.step(np.array([[[1.0, 0, 0], [0, 0, 0]]]))
    assert sim.positions()[0, 0, 1] > 2.55                              # and physics agrees
    assert np.allclose([d.half for d in big.doors], [d.half for d in base.doors])  # doors unchanged


def test_mirror_twice_is_the_identity_exactly():
    for lay in (two_door(), give_way(), apply_shifts(two_door(), ["stretched", "rotated"])):
        env = lay.env
        assert apply_shifts(lay, ["mirror", "mirror"]) == lay
        assert apply_shifts(lay, ["mirror"]) != lay
        assert env in SHIFTS


def test_rotations_and_mirrors_commute_as_the_plane_group_says():
    lay = two_door()
    assert geometry(rotate(lay, 4)) == geometry(lay)
    # mirror (x) after a quarter turn = three quarter turns after the mirror
    a = reflect(rotate(lay, 1), "x")
    b = rotate(reflect(lay, "x"), 3)
    assert geometry(a) == geometry(b)
    m = apply_shifts(lay, ["mirror"])
    assert m.spawn[0].lo[0] > 2.7 and m.doors[0].center == (2.55, 1.05)   # red door now on the right


def test_give_way_shifts_equal_the_parametrised_defaults():
    assert apply_shifts(give_way(), ["mirror"]) == give_way(bay_side=-1).replace(name="mirror")
    assert apply_shifts(give_way(), ["easy"]) == give_way(bay_width=2.0).replace(name="easy")
    both = apply_shifts(give_way(), ["easy", "mirror"])
    assert both == give_way(bay_width=2.0, bay_side=-1).replace(name="easy+mirror")
    assert geometry(apply_shifts(give_way(), ["mirror", "easy"])) == geometry(both)


def test_wrapped_and_anti_causal_keep_the_geometry():
    base = geometry(two_door())
    w = geometry(apply_shifts(two_door(), ["wrapped"]))
    assert w.pop("transition") == "wrap" and base.pop("transition") == "bounded" and w == base
    ac = apply_shifts(two_door(), ["anti_causal"])
    assert [(d.color, d.initially_open) for d in ac.doors] == [("red", False), ("blue", True)]
    assert ac.doors[0].lo == two_door().doors[0].lo and ac.walls == two_door().walls
    assert ac.to_toml() != two_door().to_toml()


def test_bad_shifts_fail_with_the_field_named():
    with pytest.raises(ValueError, match="unknown for env 'give_way'"):
        apply_shifts(give_way(), ["rotated"])
    with pytest.raises(LayoutError) as exc:
        stretch(two_door(), "y", 1.1, 0.3)                               # cuts through the red door
    assert exc.value.field == "doors[0]"
    with pytest.raises(LayoutError) as exc:
        stretch(two_door(), "x", 1.2, 0.3)                               # on a wall edge: a gap
    assert exc.value.field.startswith("walls[")
    with pytest.raises(LayoutError) as exc:
        apply_shifts(two_door(), ["wrapped", "wrapped"])
    assert exc.value.field == "transition"


@pytest.mark.parametrize("env,name", [(e, n) for e in SHIFTS for n in SHIFTS[e]])
def test_to_source_maps_the_shifted_doors_and_rooms_back_onto_the_source(env, name):
    """Every shift's inverse point map sends the shifted layout's room centres (and doors) back to
    the source's: exactly for the geometric shifts, trivially for the coordinate-keeping ones."""
    src = two_door() if env == "two_door" else give_way()
    shift = SHIFTS[env][name]
    out = shift(src)
    back = shift.to_source(src)
    if name in ("mirror", "rotated"):
        rooms = back(np.array([r.center for r in out.rooms], dtype=float))
        assert np.allclose(np.sort(rooms, axis=0), np.sort([r.center for r in src.rooms], axis=0), atol=1e-9)
        if src.doors:
            doors = back(np.array([d.center for d in out.doors], dtype=float))
            assert np.allclose(np.sort(doors, axis=0), np.sort([d.center for d in src.doors], axis=0), atol=1e-9)
    p = np.array([[0.1, -0.2], [0.3, 0.05]])
    if name not in ("mirror", "rotated"):
        assert np.array_equal(back(p), p)
