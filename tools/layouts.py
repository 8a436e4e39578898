"""Layout-shift generator: write a layout's spec (TOML), its MJCF scene and a PNG top view.

    python -m tools.layouts --list
    python -m tools.layouts --env two_door --shift rotated [--shift mirror ...] [--out DIR]
    python -m tools.layouts --env give_way                       # the default layout
    python -m tools.layouts --spec my_layout.toml [--shift NAME ...] [--out DIR]
    python -m tools.layouts --gallery assets/img/layouts     # README pictures: defaults + 7 shifts

Every written layout is loaded into its simulator (``icwm_mj.envs.make(env, layout=...)``) and
stepped once before anything is written, so what lands on disk is known to load. Next to the
three files goes ``{stem}.json``, a self-hashed manifest (``icwm_mj.io``) with each file's sha256 and
the layout hash. A malformed or impossible spec exits with status 2 and a one-line message naming the
offending field (the validator's rules: docs/layouts.md).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from icwm_mj.envs.registry import make, sim_class
from icwm_mj.io import sha256_file, write_manifest
from icwm_mj.scenes.builder import export_mjcf
from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.layout import Layout, LayoutError
from icwm_mj.scenes.shifts import SHIFTS, apply_shifts
from icwm_mj.settings import check_args, env_names
from icwm_mj.viz.layout import save_layout

DEFAULT_OUT = Path("out/layouts")


def build(layout: Layout, out: Path) -> dict[str, Path]:
    """Check ``layout`` loads and steps in its env, then write TOML, MJCF, PNG and manifest."""
    try:
        check_args(layout.env)
    except ValueError as e:
        raise LayoutError("env", str(e)) from None
    sim = make(layout.env, layout=layout, seed=0)
    sim.step(np.zeros((1, sim.n_agents, sim.action_dim)))
    stem = f"{layout.env}_{layout.name.replace('+', '_')}"
    files = {
        "spec": layout.save(out / f"{stem}.toml"),
        "mjcf": export_mjcf(layout, sim_class(layout.env).physics(), out / f"{stem}.xml"),
        "png": save_layout(layout, out / f"{stem}.png"),
    }
    manifest = {"format": "icwm-mj/layout", "schema_version": 1, "env": layout.env, "name": layout.name,
                "layout_hash": layout.hash,
                "files": {k: {"path": p.name, "sha256": sha256_file(p)} for k, p in files.items()}}
    write_manifest(out / f"{stem}.json", manifest)          # self-hashed (icwm_mj.io)
    files["manifest"] = out / f"{stem}.json"
    return files


def gallery(out: Path) -> list[Path]:
    """PNG top views of every env's default and every shift, each with a start state (seed 0)."""
    paths = []
    for env in env_names():
        for name in ["default", *SHIFTS.get(env, {})]:
            layout = default_layout(env)
            if name != "default":
                layout = apply_shifts(layout, [name])
            sim = make(env, layout=layout, seed=0)
            state = dict(zip(sim.schema.names, sim.true_state()[0]))
            paths.append(save_layout(layout, out / f"{env}_{name}.png", state=state, dpi=80))
    return paths


def listing() -> str:
    lines = []
    for env in env_names():
        shifts = SHIFTS.get(env, {})
        lines.append(f"{env}: " + (", ".join(shifts) if shifts else "(no shifts)"))
        lines += [f"  {s.name:12s} {s.description}" for s in shifts.values()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.layouts", description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group()
    src.add_argument("--env", choices=sorted(env_names()), help="start from this env's default layout")
    src.add_argument("--spec", type=Path, help="start from a layout TOML file")
    p.add_argument("--shift", action="append", default=[], metavar="NAME",
                   help="apply a shift (repeatable, applied in order)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--list", action="store_true", help="name every env and its shifts")
    p.add_argument("--gallery", type=Path, metavar="DIR",
                   help="write PNGs of every default and shifted layout (with a start state) to DIR")
    args = p.parse_args(argv)
    if args.list:
        print(listing())
        return 0
    if args.gallery:
        try:
            paths = gallery(args.gallery)
        except OSError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        for path in paths:
            print(path)
        return 0
    if args.env is None and args.spec is None:
        p.error("give --env ENV or --spec FILE.toml (or --list)")
    try:
        layout = Layout.load(args.spec) if args.spec else default_layout(args.env)
        layout = apply_shifts(layout, args.shift)
        files = build(layout, args.out)
    except (LayoutError, ValueError, OSError, RuntimeError) as exc:   # one line, never a traceback
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    for kind, path in files.items():
        print(f"{kind:8s} {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
