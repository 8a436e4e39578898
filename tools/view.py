"""A viser viewer for scenes, datasets and recorded replays, and headless replays of error densities.

    python -m tools.view PATH [--host 127.0.0.1] [--port 8080] [--model DIR]
    python -m tools.view DATASET.arrow --episode 3 --record OUT.viser --html OUT.html [--model DIR]
    python -m tools.view --density PROBE.arrow [PROBE2.arrow] --model 0.01=DIR --model 0.5=DIR [--html OUT.html]
    python -m tools.view --density PROBE.arrow [PROBE2.arrow] --maps 0.01=CELL --maps 0.5=CELL [--html OUT.html]

PATH is a layout spec (``.toml``, e.g. from ``tools.layouts --spec``), an exported MJCF (``.xml``),
a dataset (``.arrow`` with its ``.json`` manifest) or a recorded replay (``.viser``). The scene is
drawn from the MuJoCo model itself: walls, doors with their opening, agents with their colours
and headings, goals and lidar rays from the state. Datasets replay with an episode picker, a
timeline, play/pause, speed, trails and a side panel of the state's named values and the actions;
``--model DIR`` adds a world model's prediction (translucent agents) and its per-step error.

The server listens on 127.0.0.1 unless ``--host`` says otherwise, refuses a port in use (``--port
0`` takes any free one), prints the URL it really bound and stops cleanly on Ctrl-C. With
``--record`` / ``--html`` nothing is served: the replay is written (the HTML is self-contained and
opens from disk). ``--density`` replays grid-probe error maps of one model per σ over the scene,
σ as the timeline: computed from ``--model`` checkpoints on the probes, or read from the analyses'
error-map cells (``--maps``, ``maps.npz``); the probes give the scene. ``--screenshot OUT.png`` (with
``--html``) photographs the HTML in headless Chromium. Errors (bad path, unknown file kind, busy port) exit
with status 2 and one line.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from icwm_mj.viz.replay import DEFAULT_HOST, DEFAULT_PORT, ViewError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.view", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[2:6]))
    p.add_argument("path", nargs="?", type=Path, help="layout .toml, MJCF .xml, dataset .arrow or .viser recording")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"interface to listen on (default {DEFAULT_HOST})")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT}; 0: any free port)")
    p.add_argument("--model", action="append", default=[], metavar="[SIGMA=]DIR",
                   help="world-model checkpoint; with --density repeat it, one per sigma")
    p.add_argument("--episode", type=int, default=0, help="episode to record / show first (default 0)")
    p.add_argument("--record", type=Path, metavar="OUT.viser", help="write a .viser recording instead of serving")
    p.add_argument("--html", type=Path, metavar="OUT.html",
                   help="write a self-contained HTML replay instead of serving")
    p.add_argument("--screenshot", type=Path, metavar="OUT.png", help="with --html: a headless-Chromium PNG of it")
    p.add_argument("--fps", type=float, default=10.0, help="replay frames per second (default 10)")
    p.add_argument("--trail", type=int, default=30, help="trail length in steps (default 30; 0: none)")
    p.add_argument("--max-steps", type=int, default=None, help="record at most this many steps")
    p.add_argument("--density", nargs="+", type=Path, metavar="PROBE.arrow",
                   help="error-density replay over these grid-probe datasets (one per pinned agent)")
    p.add_argument("--maps", action="append", default=[], metavar="[SIGMA=]FOLDER",
                   help="with --density: an error-map cell of the analyses (maps.npz), repeatable")
    p.add_argument("--gallery", type=Path, metavar="DIR",
                   help="write the README pictures (a two_door episode, a give_way error density) to DIR")
    p.add_argument("--permutations", type=int, default=200,
                   help="with --density --model: MMD permutations per cell for the BH flags (0: no flags)")
    return p


def _check_args(args) -> None:
    for flag, path, suffix in (("--record", args.record, ".viser"), ("--html", args.html, ".html"),
                               ("--screenshot", args.screenshot, ".png")):
        if path is None:
            continue
        if path.suffix.lower() != suffix:
            raise ViewError(f"{flag} {path}: the file name must end in {suffix}")
        if path.parent != Path("") and not path.parent.exists():
            raise ViewError(f"{flag} {path}: folder {path.parent} does not exist")
    if args.screenshot is not None and args.html is None:
        raise ViewError("--screenshot photographs the --html file: give --html too")
    if args.fps <= 0:
        raise ViewError(f"--fps must be positive, got {args.fps}")
    if not 0 <= args.port <= 65535:
        raise ViewError(f"--port must be in 0..65535 (0: any free port), got {args.port}")


def _shoot(args) -> None:
    if args.screenshot is not None:
        from icwm_mj.viz.screenshot import screenshot

        try:
            print(f"png      {screenshot(args.html.resolve().as_uri(), args.screenshot)}")
        except RuntimeError as exc:
            raise ViewError(f"--screenshot: {exc}") from exc


def _serve(server, what: str) -> int:
    from icwm_mj.viz.replay import wait_forever

    print(f"tools.view: serving {what} at {server.url}  (Ctrl-C stops)", flush=True)
    code = wait_forever(server.close)
    print("tools.view: stopped", flush=True)
    return code


def gallery(out: Path, *, sigmas: Sequence[float] = (0.01, 0.5, 0.99), transitions: int = 20000,
            epochs: int = 30) -> list[Path]:
    """The README pictures: a two_door episode (scripted expert, seed 0; its last frame) and a
    give_way error-density replay (AWM, the dense world model, trained per σ on ``transitions``
    collected at that σ; paper-resolution probes, 100 per cell), one headless-Chromium shot per σ
    stacked into one PNG. The data, models and HTML files go to ``out/view-gallery/``
    (git-ignored); only the PNGs to ``out``."""
    import numpy as np
    import torch
    from PIL import Image
    from tqdm.auto import tqdm

    from icwm_mj.collect.datasets import CollectSpec, collect_to
    from icwm_mj.collect.probes import collect_probes
    from icwm_mj.experts import load_expert
    from icwm_mj.io import atomic_write_bytes
    from icwm_mj.models import AWM, ModelConfig, TrainConfig
    from icwm_mj.viz.density import load_models, load_probes, maps_from_models, record_density
    from icwm_mj.viz.replay import load_source, record_replay
    from icwm_mj.viz.screenshot import screenshot

    torch.set_num_threads(1)
    work = Path("out/view-gallery")
    paths = []
    bar = tqdm(total=2 + 2 * len(sigmas) + 1 + len(sigmas), desc="gallery", unit="step")
    ds = work / "two_door_episode.arrow"
    collect_to(ds, CollectSpec("two_door", kind="biased_optimal", episodes=1, batch=1),
               load_expert("two_door", kind="scripted"), progress=False)
    source = load_source(ds)
    record_replay(source, html_out=work / "two_door_episode.html", trail=200)
    shot = record_replay(source, html_out=work / "two_door_episode_end.html", trail=200, hold_s=60.0)["html"]
    wait = source.episode(0).steps / 10.0 + 8.0               # past the last step, into the hold
    bar.update()
    paths.append(screenshot(shot.resolve().as_uri(), out / "two_door_episode.png", wait_s=wait))
    bar.update()
    specs = []
    for sigma in sigmas:
        data = collect_to(work / f"give_way_sigma{sigma}.arrow", CollectSpec("give_way", sigma=sigma,
                          transitions=transitions, batch=32), load_expert("give_way", kind="scripted"),
                          progress=False)
        bar.update()
        folder = work / f"give_way_awm_sigma{sigma}"
        if not (folder / "manifest.json").exists():
            tr = data.transitions()
            AWM(ModelConfig(n_agents=2), TrainConfig(epochs=epochs, seed=0, progress=False, device="cpu")
                ).fit(tr, tr).save(folder)
        bar.update()
        specs.append(f"{sigma}={folder}")
    layout, probes = load_probes(collect_probes("give_way", work / "give_way_probes", progress=False))
    maps = maps_from_models(probes, load_models(specs))
    bar.update()
    record_density(layout, maps, html_out=work / "give_way_density.html", seconds_per_frame=2.0)
    rows = []
    for k, _m in enumerate(maps):       # one still per σ (same colour scale: the other maps ride along hidden)
        html = record_density(layout, maps[k:] + maps[:k], html_out=work / f"give_way_density_{k}.html",
                              seconds_per_frame=60.0)["html"]
        png = screenshot(html.resolve().as_uri(), work / f"give_way_density_{k}.png", wait_s=10.0)
        img = np.asarray(Image.open(png).convert("RGB"))
        ink = np.nonzero((img < 235).any(axis=2)[:660].any(axis=1))[0]   # rows with content, above the bar
        rows.append(img[max(ink[0] - 8, 0):ink[-1] + 8])
        bar.update()
    bar.close()
    import io

    buf = io.BytesIO()
    Image.fromarray(np.concatenate(rows)).save(buf, format="PNG", optimize=True)
    paths.append(atomic_write_bytes(out / "give_way_density.png", buf.getvalue()))
    return paths


def run(args) -> int:
    if args.gallery is not None:
        for path in gallery(args.gallery):
            print(path)
        return 0
    _check_args(args)
    headless = args.record is not None or args.html is not None
    if args.density:
        from icwm_mj.viz.density import (
            DensityServer,
            load_models,
            load_probes,
            maps_from_analyses,
            maps_from_models,
            record_density,
        )

        if args.path is not None:
            raise ViewError("--density takes probe datasets, not a PATH")
        if args.permutations < 0:
            raise ViewError(f"--permutations must be >= 0, got {args.permutations}")
        layout, probes = load_probes(args.density)
        maps = maps_from_analyses(args.maps) if args.maps else []
        if args.model or not args.maps:
            maps += maps_from_models(probes, load_models(args.model), flag=args.permutations > 0,
                                     n_permutations=max(args.permutations, 1))
        if headless:
            for kind, path in record_density(layout, maps, viser_out=args.record, html_out=args.html).items():
                print(f"{kind:8s} {path}")
            _shoot(args)
            return 0
        return _serve(DensityServer(layout, maps, host=args.host, port=args.port), "an error-density replay")
    if args.path is None:
        raise ViewError("give a PATH (layout .toml, MJCF .xml, dataset .arrow or .viser recording) or --density")
    from icwm_mj.viz.replay import RecordingServer, ReplayServer, attach_model, load_source, record_replay

    source = load_source(args.path)
    if len(args.model) > 1:
        raise ViewError("one --model per replay (repeat --model only with --density)")
    if args.model:
        attach_model(source, args.model[0].rpartition("=")[2])
    if source.kind == "recording":
        if headless:
            raise ViewError(f"{args.path} is already a recording")
        return _serve(RecordingServer(args.path, host=args.host, port=args.port), str(args.path))
    if not 0 <= args.episode < source.n_episodes:
        raise ViewError(f"--episode {args.episode}: {args.path} has {source.n_episodes} episode(s)")
    if headless:
        out = record_replay(source, viser_out=args.record, html_out=args.html, episode=args.episode, fps=args.fps,
                            trail=args.trail, max_steps=args.max_steps)
        for kind, path in out.items():
            print(f"{kind:8s} {path}")
        _shoot(args)
        return 0
    server = ReplayServer(source, host=args.host, port=args.port, fps=args.fps, trail=args.trail)
    if args.episode:
        server.episode.value = args.episode
    return _serve(server, str(args.path))


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return run(args)
    except ViewError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
