import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from icwm_mj.envs import make
from icwm_mj.scenes.defaults import give_way, navigation, two_door
from icwm_mj.scenes.shifts import apply_shifts
from icwm_mj.viz.layout import plot_layout, save_layout


def test_every_default_draws_its_walls_doors_rooms_and_spawns():
    for lay in (navigation(3), give_way(), two_door(), apply_shifts(two_door(), ["wrapped"])):
        ax = plot_layout(lay)
        n = len(ax.patches)
        assert n >= len(lay.walls) + 2 * len(lay.doors) + len(lay.rooms) + len(lay.spawn)
        x0, x1 = ax.get_xlim()
        assert x0 < lay.bounds.lo[0] and x1 > lay.bounds.hi[0]
        plt.close(ax.figure)


def test_state_draws_agents_and_the_door_opening():
    sim = make("two_door", seed=0)
    sim.set_door("red", True)
    state = dict(zip(sim.schema.names, sim.true_state()[0]))
    ax = plot_layout(sim.layout, state=state)
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 2 and np.allclose(circles[0].center, sim.positions()[0, 0])
    red = [p for p in ax.patches if getattr(p, "get_hatch", lambda: None)() == "//"]
    assert len(red) == 1 and np.isclose(red[0].get_y(), 0.9 + 0.3)     # slid open by its length
    plt.close(ax.figure)


def test_save_layout_writes_a_png(tmp_path):
    path = save_layout(give_way(), tmp_path / "gw.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
