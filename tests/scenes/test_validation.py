"""The layout validator proves what the env will do, or refuses in seconds naming the field.

One regression test per finding of issue 15, and a property-based test: every generated spec
either builds and steps with agents and goals in free space, or is refused with a LayoutError.
"""

from __future__ import annotations

import copy
import os
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from icwm_mj.envs import make
from icwm_mj.scenes.defaults import default_layout, navigation
from icwm_mj.scenes.layout import (
    Layout,
    LayoutError,
    Rect,
    capacity_shortfall,
    draw_separated,
    min_separation,
)
from icwm_mj.settings import SETTINGS

FAST = 5.0   # seconds: no bad input may take longer than this to be refused


def _nav(**changes) -> dict:
    d = navigation(2).to_dict()
    d.update(copy.deepcopy(changes))
    return d


def _refused(spec: dict, field: str) -> LayoutError:
    t0 = time.perf_counter()
    with pytest.raises(LayoutError) as err:
        Layout.from_dict(spec)
    assert time.perf_counter() - t0 < FAST
    assert err.value.field == field, str(err.value)
    assert repr(field) in str(err.value)
    return err.value


def _region(lo, hi) -> dict:
    return {"lo": list(lo), "hi": list(hi)}


# ---------------------------------------------------------------------- hangs
@pytest.mark.parametrize("n", [100, 10**30, 1, 0, -3, 17])
def test_agent_counts_outside_the_limits_are_refused_at_once(n):
    _refused(_nav(n_agents=n), "n_agents")


def test_a_spawn_region_too_small_for_its_agents_is_refused():
    err = _refused(_nav(n_agents=4, spawn=[_region((0, 0), (0.1, 0.1))]), "spawn")
    assert "room" in str(err)
    _refused(_nav(n_agents=16, goal_region=_region((0, 0), (0.3, 0.3))), "goal_region")


def test_fixed_goals_with_small_per_agent_spawn_regions_build_and_are_honoured():
    goals = [[0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]
    spawn = [_region((-1, 0.5), (-0.95, 0.55)), _region((0.9, -0.6), (0.95, -0.55)), _region((0, 0), (0.01, 0.01))]
    d = _nav(n_agents=3, goals=goals, spawn=spawn)
    d.pop("goal_region")
    t0 = time.perf_counter()
    sim = make("navigation", layout=Layout.from_dict(d), batch=128, seed=0)
    assert time.perf_counter() - t0 < FAST
    pos = sim.positions()
    for i, s in enumerate(spawn):
        assert np.all((pos[:, i] >= s["lo"]) & (pos[:, i] <= s["hi"])), f"agent {i} outside spawn[{i}]"
    assert np.array_equal(sim.goals(), np.broadcast_to(np.array(goals), (128, 3, 2)))


def test_the_bounded_draw_falls_back_to_the_lattice_and_keeps_its_promise():
    rng = np.random.default_rng(0)
    box = Rect(lo=(0.0, 0.0), hi=(1.0, 1.0))
    boxes = [box] * 25                                   # a 5 x 5 lattice at spacing 0.25: exactly full
    assert capacity_shortfall(boxes, 0.25) is None and capacity_shortfall(boxes + [box], 0.25) == 25
    t0 = time.perf_counter()
    pts = draw_separated(rng, boxes, 0.25)               # rejection runs out, the lattice succeeds
    assert time.perf_counter() - t0 < FAST
    d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    assert np.all(d[~np.eye(25, dtype=bool)] >= 0.25 - 1e-9) and np.all((pts >= 0) & (pts <= 1))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.01, 1.5), st.floats(0.01, 1.5)),
                min_size=1, max_size=10), st.floats(0.05, 0.6), st.integers(0, 2**32 - 1))
def test_boxes_that_pass_the_capacity_check_always_get_their_points(raw, spacing, seed):
    boxes = [Rect(lo=(x, y), hi=(x + w, y + h)) for x, y, w, h in raw]
    boxes = [boxes[i % len(boxes)] for i in range(len(raw) * 2)]     # repeated boxes, as shared spawn
    if capacity_shortfall(boxes, spacing) is not None:
        return
    pts = draw_separated(np.random.default_rng(seed), boxes, spacing, tries=0)   # lattice only
    for p, b in zip(pts, boxes):
        assert b.lo[0] - 1e-9 <= p[0] <= b.hi[0] + 1e-9 and b.lo[1] - 1e-9 <= p[1] <= b.hi[1] + 1e-9
    gaps = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    assert np.all(gaps[~np.eye(len(pts), dtype=bool)] >= spacing - 1e-9)


# ---------------------------------------------------------------------- memory
@pytest.mark.parametrize("changes, field", [
    ({"agent_radius": 1e-12}, "agent_radius"),
    ({"agent_radius": 50.0}, "agent_radius"),
    ({"bounds": _region((-1000, -1000), (1000, 1000)), "agent_radius": 0.01}, "bounds"),  # 6.4e10 cells
])
def test_grids_too_large_to_allocate_are_refused_before_allocation(changes, field):
    _refused(_nav(**changes), field)


# ---------------------------------------------------------------------- accepted but impossible
def test_a_goal_region_walled_off_from_the_spawn_region_is_refused():
    walls = navigation(2).to_dict()["walls"] + [{"name": "mid", "lo": [-0.05, -1.1], "hi": [0.05, 1.1]}]
    _refused(_nav(walls=walls, spawn=[_region((-1, -1), (-0.2, 1))], goal_region=_region((0.2, -1), (1, 1))),
             "goal_region")
    # a doorway one agent wide (0.2 + margin) joins them again
    walls = navigation(2).to_dict()["walls"] + [{"name": "mid_s", "lo": [-0.05, -1.1], "hi": [0.05, -0.12]},
                                                 {"name": "mid_n", "lo": [-0.05, 0.12], "hi": [0.05, 1.1]}]
    Layout.from_dict(_nav(walls=walls, spawn=[_region((-1, -1), (-0.2, 1))], goal_region=_region((0.2, -1), (1, 1))))
    # a doorway narrower than the agent does not
    walls[-2]["hi"][1], walls[-1]["lo"][1] = -0.09, 0.09
    _refused(_nav(walls=walls, spawn=[_region((-1, -1), (-0.2, 1))], goal_region=_region((0.2, -1), (1, 1))),
             "goal_region")


def test_a_fixed_goal_behind_a_wall_names_that_goal():
    walls = navigation(2).to_dict()["walls"] + [{"name": "box_s", "lo": [0.3, 0.3], "hi": [0.9, 0.35]},
                                                 {"name": "box_n", "lo": [0.3, 0.85], "hi": [0.9, 0.9]},
                                                 {"name": "box_w", "lo": [0.3, 0.35], "hi": [0.35, 0.85]},
                                                 {"name": "box_e", "lo": [0.85, 0.35], "hi": [0.9, 0.85]}]
    d = _nav(walls=walls, spawn=[_region((-1, -1), (0, 0))], goals=[[-0.5, 0.5], [0.6, 0.6]])
    d.pop("goal_region")
    _refused(d, "goals[1]")


def test_tools_and_make_share_the_agent_limits():
    from icwm_mj.envs.registry import resolve_layout
    for n in (2, 7, 16):
        assert make("navigation", n_agents=n).n_agents == n == resolve_layout("navigation", navigation(n), n).n_agents
    with pytest.raises(ValueError, match="n_agents"):
        make("navigation", n_agents=17)
    with pytest.raises(LayoutError, match="n_agents"):
        navigation(17)
    assert SETTINGS["give_way"].scene.agent_range == SETTINGS["two_door"].scene.agent_range == (2, 2)


# ---------------------------------------------------------------------- accepted but ignored
L_WALLS = [{"name": "L_foot", "lo": [-0.5, -0.5], "hi": [0.5, -0.4]},
           {"name": "L_leg", "lo": [-0.5, -0.4], "hi": [-0.4, 0.5]}]


def test_regions_overlapping_an_interior_wall_are_refused():
    walls = navigation(2).to_dict()["walls"] + L_WALLS
    _refused(_nav(walls=walls), "spawn[0]")
    _refused(_nav(walls=walls, spawn=[_region((0, 0), (1, 1))]), "goal_region")


def test_agents_and_goals_never_start_inside_an_interior_wall():
    walls = navigation(2).to_dict()["walls"] + L_WALLS
    lay = Layout.from_dict(_nav(n_agents=4, walls=walls, spawn=[_region((0.0, -0.3), (1, 1))],
                                goal_region=_region((-1, -1), (1, -0.7))))
    sim = make("navigation", layout=lay, batch=384, seed=0)           # 1,536 agents and goals
    r = lay.agent_radius
    for pts in (sim.positions().reshape(-1, 2), sim.goals().reshape(-1, 2)):
        assert min(lay.wall_clearance(x, y) for x, y in pts) >= r - 1e-9
    for _ in range(5):
        sim.step(np.random.default_rng(0).uniform(-1, 1, (384, 4, 2)))


def test_fields_an_env_would_ignore_are_refused():
    d = _nav(goals=[[0.5, 0.5], [-0.5, -0.5]])                        # goals and goal_region both
    _refused(d, "goal_region")
    _refused(_nav(transition="wrap"), "transition")                    # navigation does not wrap
    door = {"name": "d", "color": "red", "lo": [0.0, 0.0], "hi": [0.1, 0.1]}
    _refused(_nav(doors=[door]), "doors")
    gw = default_layout("give_way").to_dict()
    gw.pop("goals")
    gw["goal_region"] = _region((2.0, -0.02), (2.2, 0.02))
    _refused(gw, "goal_region")                                        # give_way uses fixed goals
    td = default_layout("two_door").to_dict()
    td["goal_region"] = _region((0.5, 0.5), (0.6, 0.6))
    _refused(td, "goal_region")                                        # two_door has no goals


def test_give_way_with_a_shared_spawn_region_never_overlaps_its_agents():
    gw = default_layout("give_way").to_dict()
    gw["spawn"] = [_region((-2.3, -0.03), (-1.5, 0.03))]
    sim = make("give_way", layout=Layout.from_dict(gw), batch=64, seed=0)
    gap = np.linalg.norm(sim.positions()[:, 0] - sim.positions()[:, 1], axis=-1)
    assert gap.min() >= min_separation(0.16) - 1e-9


# ---------------------------------------------------------------------- our words, not MuJoCo's; names
@pytest.mark.parametrize("changes, field", [
    ({"bounds": _region((-1e300, -1e300), (1e300, 1e300))}, "bounds.lo[0]"),
    ({"walls": [{"name": "a", "lo": [-1.15, -1.15], "hi": [1.15, -1.1]},
                {"name": "a", "lo": [-1.15, 1.1], "hi": [1.15, 1.15]}]}, "walls[1].name"),
    ({"walls": [{"name": "", "lo": [-1.15, -1.15], "hi": [1.15, -1.1]},
                {"name": "0", "lo": [-1.15, 1.1], "hi": [1.15, 1.15]}]}, "walls[1].name"),
    ({"walls": [{"name": "a/b", "lo": [-1.15, -1.15], "hi": [1.15, -1.1]}]}, "walls[0].name"),
    ({"name": "../x"}, "name"), ({"name": "a/b"}, "name"), ({"name": ""}, "name"), ({"name": ".hidden"}, "name"),
    ({"env": "soccer"}, "env"),
    ({"walls": [{"name": "far", "lo": [5.0, 5.0], "hi": [6.0, 6.0]}]}, "walls[0]"),   # outside bounds
])
def test_bad_numbers_and_names_are_named(changes, field):
    _refused(_nav(**changes), field)


# ---------------------------------------------------------------------- property-based
def _rect(draw, lo: float, hi: float) -> dict:
    """A rectangle in [lo, hi]^2: mostly small ones (that fit), sometimes any (or degenerate)."""
    if draw(st.booleans()):
        x0, x1 = sorted(draw(st.floats(lo, hi)) for _ in range(2))
        y0, y1 = sorted(draw(st.floats(lo, hi)) for _ in range(2))
        return _region((x0, y0), (x1, y1))
    cx, cy = draw(st.floats(lo, hi)), draw(st.floats(lo, hi))
    w, h = draw(st.floats(0.001, 0.8)), draw(st.floats(0.001, 0.8))
    return _region((cx - w / 2, cy - h / 2), (cx + w / 2, cy + h / 2))


@st.composite
def specs(draw) -> dict:
    """Mutations of the default layouts: agent counts, radii, spawn regions, goals, walls, names."""
    env = draw(st.sampled_from(sorted(SETTINGS)))
    d = default_layout(env).to_dict()
    (bx0, by0), (bx1, by1) = d["bounds"]["lo"], d["bounds"]["hi"]
    span = (min(bx0, by0) - 0.3, max(bx1, by1) + 0.3)
    for op in draw(st.lists(st.sampled_from(["agents", "radius", "spawn", "goals", "region", "wall", "name",
                                             "bounds"]), max_size=4)):
        if op == "agents":
            d["n_agents"] = draw(st.one_of(st.integers(2, 6), st.integers(2, 6), st.integers(-2, 20),
                                           st.just(10**30)))
        elif op == "radius":
            d["agent_radius"] = draw(st.one_of(st.floats(0.02, 0.3), st.floats(0.02, 0.3),
                                               st.sampled_from([1e-12, 0.0, -0.1, 1e6, float("nan")])))
        elif op == "spawn":
            n = d["n_agents"]
            k = draw(st.sampled_from([1, n if isinstance(n, int) and 0 < n < 20 else 1]))
            d["spawn"] = [_rect(draw, *span) for _ in range(k)]
        elif op == "goals" and env != "two_door":
            n = d["n_agents"] if isinstance(d["n_agents"], int) and 0 < d["n_agents"] < 20 else 2
            d["goals"] = [[draw(st.floats(*span)), draw(st.floats(*span))] for _ in range(n)]
            d.pop("goal_region", None)
        elif op == "region" and env == "navigation":
            d["goal_region"] = _rect(draw, *span)
            d["goals"] = []
        elif op == "wall":
            d["walls"] = d["walls"] + [{"name": f"extra{len(d['walls'])}", **_rect(draw, *span)}]
        elif op == "name":
            d["name"] = draw(st.one_of(st.sampled_from(["mine", "a+b", "x.y-1", "../x", "a/b", "", " ", "ü"]),
                                       st.text(min_size=0, max_size=12)))
        elif op == "bounds":
            f = draw(st.sampled_from([1e300, 1e4, 0.5, 1.0]))
            d["bounds"] = _region((bx0 * f, by0 * f), (bx1 * f, by1 * f))
    return d


@settings(max_examples=int(os.environ.get("ICWM_HYPOTHESIS_EXAMPLES", 60)), deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(specs(), st.integers(0, 2**16))
def test_every_spec_builds_and_steps_in_free_space_or_is_refused_in_seconds(spec, seed):
    t0 = time.perf_counter()
    try:
        lay = Layout.from_dict(spec)
    except LayoutError as err:
        assert time.perf_counter() - t0 < FAST
        assert isinstance(err.field, str) and err.field and repr(err.field) in str(err)
        event(f"refused: {err.field.split('[')[0].split('.')[0]}")
        return
    event(f"built: {lay.env}")
    sim = make(lay.env, layout=lay, batch=8, seed=seed)
    r, n = lay.agent_radius, lay.n_agents
    sep = min_separation(r)
    for _ in range(2):
        pos = sim.positions()
        for b in range(8):
            for i in range(n):
                x, y = pos[b, i]
                region = lay.spawn[i if len(lay.spawn) == n else 0]
                assert region.lo[0] - 1e-9 <= x <= region.hi[0] + 1e-9
                assert region.lo[1] - 1e-9 <= y <= region.hi[1] + 1e-9
                assert lay.wall_clearance(x, y) >= r - 1e-9
            gaps = np.hypot(*(pos[b, :, None] - pos[b, None]).transpose(2, 0, 1))
            assert np.all(gaps[~np.eye(n, dtype=bool)] >= sep - 1e-9)
        if lay.goals:
            assert np.array_equal(sim.goals(), np.broadcast_to(np.array(lay.goals, float), (8, n, 2)))
        elif lay.goal_region is not None:
            g = sim.goals().reshape(-1, 2)
            assert np.all((g >= np.array(lay.goal_region.lo) - 1e-9) & (g <= np.array(lay.goal_region.hi) + 1e-9))
            assert min(lay.wall_clearance(x, y) for x, y in g) >= r - 1e-9
        res = sim.step(np.random.default_rng(seed).uniform(-1, 1, (8, n, sim.action_dim)))
        assert np.isfinite(res.state).all()
        sim.reset()
    assert time.perf_counter() - t0 < 3 * FAST


def test_the_largest_allowed_spec_validates_in_seconds():
    from icwm_mj.scenes.layout import MAX_GRID_CELLS, MAX_WALLS, Wall
    rng = np.random.default_rng(0)
    walls: list[Wall] = []
    while len(walls) < MAX_WALLS:                        # 256 posts around a clear centre
        x, y = rng.uniform(-9.5, 9.5, 2)
        w = Wall(name=f"w{len(walls)}", lo=(x, y), hi=(x + 0.05, y + 0.4))
        if (abs(x) > 2.2 or abs(y) > 2.2) and all(w.overlap_area(k) <= 1e-12 for k in walls):
            walls.append(w)
    t0 = time.perf_counter()
    lay = Layout(env="navigation", name="big", bounds=Rect(lo=(-10, -10), hi=(10, 10)), n_agents=16,
                 agent_radius=0.08, walls=tuple(walls), spawn=(Rect(lo=(-2, -2), hi=(-0.5, -0.5)),),
                 goal_region=Rect(lo=(0.5, 0.5), hi=(2, 2)))
    assert time.perf_counter() - t0 < FAST
    assert lay.free_grid()[2].size == MAX_GRID_CELLS
