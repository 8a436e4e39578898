"""Offscreen rendering with dm_control: frames of a real (scripted two-door) episode follow the
agents as they move, a masked agent is not drawn, and GIF / MP4 files decode to the frames written."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.envs.schema import MISSING
from icwm_mj.viz.render import EpisodeRenderer, RenderError, main, render_episode, scene_xml, write_video
from icwm_mj.viz.replay import load_source

GREEN = np.array([0.20, 0.75, 0.35]) * 255     # agent1's colour (AGENT_COLORS[1]); no wall or door has it


@pytest.fixture(scope="module")
def episode(scripted_episodes):
    return scripted_episodes("two_door", episodes=1, max_steps=30, batch=1)


@pytest.fixture(scope="module")
def renderer(episode):
    source = load_source(episode)
    with EpisodeRenderer(scene_xml(source), layout=source.layout, width=240, height=160) as r:
        yield source, r


def _green_centroid(img: np.ndarray) -> np.ndarray | None:
    near = np.abs(img.astype(float) - GREEN).max(axis=-1) < 40
    if near.sum() < 5:
        return None
    rows, cols = np.nonzero(near)
    return np.array([cols.mean(), rows.mean()])


def test_frames_follow_the_agents(renderer):
    source, r = renderer
    ep = source.episode(0)
    names = source.state_names
    ix, iy = names.index("agent1.x"), names.index("agent1.y")
    steps = [0, 15, 30]
    frames = r.frames(ep.states[steps], names)
    assert frames.shape == (3, 160, 240, 3) and frames.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1]) and not np.array_equal(frames[1], frames[2])
    np.testing.assert_array_equal(r.frames(ep.states[steps[:1]], names)[0], frames[0])   # a pure function of the state
    c0 = _green_centroid(frames[0])
    for k, t in enumerate(steps[1:], start=1):
        moved = ep.states[t, [ix, iy]] - ep.states[0, [ix, iy]]
        if np.linalg.norm(moved) < 0.05:
            continue
        shift = _green_centroid(frames[k]) - c0
        world_in_pixels = np.array([moved[0], -moved[1]])          # top-down: x right, y up
        cos = shift @ world_in_pixels / (np.linalg.norm(shift) * np.linalg.norm(world_in_pixels))
        assert cos > 0.9, (t, moved, shift)


def test_a_masked_agent_is_not_drawn(renderer):
    source, r = renderer
    state = dict(zip(source.state_names, source.episode(0).states[0].tolist()))
    assert _green_centroid(r.frame(state)) is not None
    hidden = {**state, "agent1.x": MISSING, "agent1.y": MISSING}
    assert _green_centroid(r.frame(hidden)) is None
    assert _green_centroid(r.frame(state)) is not None          # and it comes back


def test_gif_and_mp4_hold_the_frames(tmp_path, episode):
    from PIL import Image

    gif = render_episode(episode, tmp_path / "ep.gif", max_steps=4, width=160, height=120, fps=5)
    with Image.open(gif) as im:
        assert im.n_frames == 5 and im.size == (160, 120) and im.info["duration"] == 200
    av = pytest.importorskip("av")
    frames = np.random.default_rng(0).integers(0, 255, (3, 121, 161, 3), dtype=np.uint8)
    mp4 = write_video(frames, tmp_path / "x.mp4", fps=10)
    with av.open(str(mp4)) as c:
        decoded = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(decoded) == 3 and decoded[0].shape == (120, 160, 3)   # odd sides cropped to even
    with pytest.raises(RenderError, match="format"):
        write_video(frames, tmp_path / "x.avi")


def test_cli(tmp_path, episode, capsys):
    out = tmp_path / "cli.gif"
    assert main([str(episode), "--out", str(out), "--max-steps", "2", "--width", "96", "--height", "64"]) == 0
    assert out.exists() and capsys.readouterr().out.strip() == str(out)
    assert main([str(episode), "--out", str(tmp_path / "x.png")]) == 2
    assert "format" in capsys.readouterr().err
    assert main([str(tmp_path / "none.arrow"), "--out", str(out)]) == 2
