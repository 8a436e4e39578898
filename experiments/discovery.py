"""The σ study (claim C3): does causal-graph error fall as the interventional strength σ grows?

``python -m experiments.discovery --env E [--profile smoke|paper] [--seeds N]`` collects D_σ for
σ in {0.01, 0.25, 0.5, 0.75, 0.99} x the env's observation modes x seeds (the profile's
cardinality), runs PC and PCMCI+ with the env's discovery settings on the discovery view, scores
each graph against the ground truth (``typical`` edges), and writes ``--out`` (default
``runs/discovery``; ``--out results/discovery`` refreshes the committed study):

* ``ENV-PROFILE.csv``: one row per run (metrics, seconds, transitions);
* ``spearman-PROFILE.csv``: Spearman(σ, metric) and p-value per env x obs x algorithm x metric;
* ``ENV-PROFILE.png`` / ``.pdf``: the paper's discovery figure (metric vs σ, ±1 sd over seeds);
* ``truth-ENV.png``: the ground truth's edge fractions on the discovery view;
* ``README.md``: the tables and the per-env verdict on C3, regenerated from every CSV present.

Each finished run is kept under ``data/discovery/ENV/PROFILE/runs`` and reused (interrupt and
rerun to resume). ``--report`` only regenerates the report from the CSVs; ``--from-runs`` writes the
tables from the runs finished so far (a study still running elsewhere). ``--set KEY=VALUE`` runs the
study with one of the env's discovery settings changed (e.g. ``px_own_past_when_determined=1e-3``),
its runs kept apart under ``runs-KEY=VALUE``; such a study is not written to ``results/discovery``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from icwm_mj.discovery.study import METRICS, STUDY_SIGMAS, sigma_study, spearman_table
from icwm_mj.io import atomic_write_text
from icwm_mj.settings import DiscoverySettings, env_names, settings_for

OUT = Path("runs/discovery")
ENVS = tuple(sorted(env_names()))
FIG_METRICS = (("shd", "SHD (binary)"), ("spectral_binary", "spectral (binary)"),
               ("frobenius_binary", "Frobenius (binary)"), ("l1_shd", "SHD (soft, κ=1)"),
               ("spectral", "spectral (soft, κ=1)"), ("frobenius", "Frobenius (soft, κ=1)"),
               ("auroc", "AUROC"), ("average_precision", "AP"))
CSV_FIELDS = ("env", "n_agents", "obs", "sigma", "seed", "algorithm", "profile", "expert", "transitions", "episodes",
              "seconds", "true_edges", "found_edges", "atypical_entries", "shd", "l1_shd", "frobenius",
              "frobenius_binary", "spectral", "spectral_binary", "normalized_spectral",
              "normalized_spectral_binary", "auroc", "average_precision", "shd_definite", "auroc_definite",
              "average_precision_definite", "shd_acting", "auroc_acting", "average_precision_acting",
              "subresolution_entries", "dropped")


def write_csv(path: Path, rows: list[dict], fields) -> None:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (";".join(r[k]) if isinstance(r.get(k), list) else r.get(k)) for k in fields})
    atomic_write_text(path, buf.getvalue())


def read_csv(path: Path) -> list[dict]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            if k in ("env", "obs", "algorithm", "profile", "dropped", "expert"):
                continue
            try:
                r[k] = float(v)
            except (TypeError, ValueError):
                pass
    return rows


def figure(rows: list[dict], env: str, profile: str, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 4, figsize=(16, 7), constrained_layout=True)
    groups = sorted({(r["obs"], r["algorithm"]) for r in rows})
    for ax, (metric, title) in zip(axes.ravel(), FIG_METRICS):
        for obs, alg in groups:
            rs = [r for r in rows if r["obs"] == obs and r["algorithm"] == alg]
            sig = sorted({r["sigma"] for r in rs})
            vals = [[r[metric] for r in rs if r["sigma"] == s and np.isfinite(r[metric])] for s in sig]
            mean = np.array([np.mean(v) if v else np.nan for v in vals])
            sd = np.array([np.std(v) if v else np.nan for v in vals])
            line, = ax.plot(sig, mean, marker="o", ls="-" if alg == "pcmciplus" else "--",
                            label=f"{'PCMCI+' if alg == 'pcmciplus' else 'PC'} / {obs}")
            ax.fill_between(sig, mean - sd, mean + sd, color=line.get_color(), alpha=0.2)
        ax.set_title(title)
        ax.set_xlabel("σ")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{env}: recovered-graph error vs σ ({profile} profile, ±1 sd over seeds)")
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"{env}-{profile}.{ext}"
        # no creation date in the PDF: a rerun with the same numbers leaves the file as it was
        fig.savefig(p, dpi=110, metadata={"CreationDate": None} if ext == "pdf" else None)
        paths.append(p)
    plt.close(fig)
    return paths


def truth_figure(env: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from icwm_mj.discovery.truth import ground_truth_graph
    from icwm_mj.discovery.view import discovery_view
    from icwm_mj.envs.registry import make

    # the expert the study's datasets were collected with (the truth's states follow it)
    expert = None
    for m in sorted(Path("data/discovery").glob(f"{env}/*/full/seed0/*.json")):
        eid = json.loads(m.read_text()).get("expert_id", "")
        from icwm_mj.experts import load_expert
        expert = load_expert(env, kind="scripted" if eid.startswith("scripted") else "default")
        break
    g = ground_truth_graph(env, expert=expert)
    sim = make(env)
    v = discovery_view(sim.schema, sim.action_schema, thrust=False)   # the truth measures the raw view
    f = g.sub("fractions", v.names, v.state_names)
    fig, ax = plt.subplots(figsize=(0.45 * len(v.state_names) + 3, 0.35 * len(v.names) + 2),
                           constrained_layout=True)
    im = ax.imshow(f, vmin=0, vmax=1, cmap="viridis")
    ax.set_xticks(range(len(v.state_names)), v.state_names, rotation=90, fontsize=7)
    ax.set_yticks(range(len(v.names)), v.names, fontsize=7)
    for i, j in zip(*np.nonzero(f >= 0.5)):
        ax.text(j, i, "•", ha="center", va="center", color="red", fontsize=8)
    ax.set_xlabel("output (t+1)")
    ax.set_ylabel("input (t)")
    ax.set_title(f"{env} ground truth ({g.meta['expert']}): fraction of states (• typical)", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.6)
    p = out / f"truth-{env}.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _fmt(x: float, nd: int = 3) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def report(out: Path = OUT) -> Path:
    """Regenerate ``README.md`` (and the Spearman CSVs) from every ``ENV-PROFILE.csv`` present."""
    tables = sorted(out.glob("*-*.csv"))
    tables = [t for t in tables if not t.name.startswith("spearman")]
    lines = ["# Causal discovery vs interventional strength σ (claim C3)", "",
             "Generated by `python -m experiments.discovery` (see docs/measurements.md, \"Causal discovery\", for "
             "settings, the discovery view and the ground truth). Graph error is scored on the "
             "discovery view against the ground truth's `typical` edges.", ""]
    by_profile: dict[str, list[dict]] = {}
    for t in tables:
        env, profile = t.stem.rsplit("-", 1)
        by_profile.setdefault(profile, []).extend(read_csv(t))
    for profile, rows in sorted(by_profile.items()):
        sp = spearman_table(rows, metrics=METRICS + ("shd_definite",))
        write_csv(out / f"spearman-{profile}.csv", sp,
                  ("env", "obs", "algorithm", "metric", "rho", "p", "n", "n_sigma"))
        lines += [f"## Profile `{profile}`", ""]
        lines += ["### Mean metrics per σ (over seeds)", "",
                  "| env | obs | alg | σ | runs | transitions | true edges | SHD | SHD definite | SHD acting | "
                  "AUROC | AUROC acting | AP | spectral (bin) | Frobenius (bin) | seconds |", "|" + "---|" * 16]
        for key in sorted({(r["env"], r["obs"], r["algorithm"]) for r in rows}):
            for s in sorted({r["sigma"] for r in rows}):
                rs = [r for r in rows if (r["env"], r["obs"], r["algorithm"]) == key and r["sigma"] == s]
                if not rs:
                    continue

                def m(k, rs=rs):
                    v = [r.get(k) for r in rs if isinstance(r.get(k), float) and np.isfinite(r.get(k))]
                    return float(np.mean(v)) if v else float("nan")

                def opt(k, nd):   # a score the older rows (truth before version 6) lack
                    v = m(k)
                    return "–" if math.isnan(v) else f"{v:.{nd}f}"
                lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {s:.2f} | {len(rs)} | {m('transitions'):.0f} | "
                             f"{m('true_edges'):.0f} | {m('shd'):.1f} | {m('shd_definite'):.1f} | "
                             f"{opt('shd_acting', 1)} | {_fmt(m('auroc'))} | {opt('auroc_acting', 3)} | "
                             f"{_fmt(m('average_precision'))} | {_fmt(m('spectral_binary'), 2)} | "
                             f"{_fmt(m('frobenius_binary'), 2)} | {m('seconds'):.2f} |")
        lines += ["", "### Spearman(σ, metric) over all runs (ρ < 0 for an error metric, ρ > 0 for AUROC/AP, "
                  "means recovery improves with σ)", "",
                  "| env | obs | alg | normalized spectral ρ (p) | SHD ρ (p) | Frobenius soft ρ (p) | "
                  "AUROC ρ (p) | AP ρ (p) | C3 (on the normalized spectral distance) |", "|" + "---|" * 9]
        for key in sorted({(r["env"], r["obs"], r["algorithm"]) for r in sp}):
            d = {r["metric"]: r for r in sp if (r["env"], r["obs"], r["algorithm"]) == key}

            def c(k, d=d):
                r = d.get(k)
                return "–" if r is None else f"{_fmt(r['rho'], 2)} ({r['p']:.1g})"
            verdict = _verdict(d)
            lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {c('normalized_spectral')} | {c('shd')} | "
                         f"{c('frobenius')} | {c('auroc')} | {c('average_precision')} | {verdict} |")
        lines += [""]
        for env in sorted({r["env"] for r in rows}):
            lines += [f"![{env}]({env}-{profile}.png)", ""]
    notes = out / "NOTES.md"
    if notes.exists():
        lines += [notes.read_text().strip(), ""]
    path = out / "README.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def _verdict(d: dict) -> str:
    """One test, on the paper's metric: agree when the normalized spectral distance falls with σ at
    p < 0.05, disagree when it rises at p < 0.05, otherwise no significant trend. (SHD and binary
    Frobenius = √SHD are one statistic: counting both would test the same ranks twice.)"""
    e = d.get("normalized_spectral")
    if e is not None and int(e.get("n_sigma", 0)) < len(STUDY_SIGMAS):
        return f"incomplete ({int(e['n_sigma'])} of {len(STUDY_SIGMAS)} σ)"
    if e is None or not np.isfinite(e["rho"]):
        return "no trend (constant)"
    if e["rho"] < 0 and e["p"] < 0.05:
        return "**agrees**"
    if e["rho"] > 0 and e["p"] < 0.05:
        return "**disagrees** (error rises)"
    return "no significant trend"


def parse_overrides(items: list[str]) -> dict:
    """``KEY=VALUE`` strings (VALUE as JSON; a bare word as a string) as DiscoverySettings
    overrides; an unknown key or a malformed item is a ValueError that names it."""
    fields = {f.name for f in dataclasses.fields(DiscoverySettings)}
    out = {}
    for item in items:
        key, eq, raw = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        if key not in fields:
            raise ValueError(f"--set {key}: not a DiscoverySettings field (known: {', '.join(sorted(fields))})")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", choices=ENVS, action="append", help="env (repeat for several; default all)")
    ap.add_argument("--profile", default="smoke", choices=("smoke", "paper"))
    ap.add_argument("--seeds", type=int, default=None, help="seeds 0 .. N-1 (default: smoke 2, paper 5)")
    ap.add_argument("--obs", action="append", help="observation modes (default: every mode of the env)")
    ap.add_argument("--out", type=Path, default=OUT,
                    help=f"tables, figures, README.md (default {OUT}; results/discovery: the committed study)")
    ap.add_argument("--report", action="store_true", help="only regenerate the report from the CSVs")
    ap.add_argument("--from-runs", action="store_true",
                    help="write each env's table from the runs finished so far (no new runs), then report")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one of the env's DiscoverySettings for this study (VALUE as JSON, "
                         "e.g. px_own_past_when_determined=1e-3; repeat); its runs are kept apart")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    out: Path = args.out
    envs = args.env or list(ENVS)
    try:
        overrides = parse_overrides(args.set)
    except ValueError as err:
        raise SystemExit(f"experiments.discovery: {err}") from None
    if overrides and out.resolve() == Path("results/discovery").resolve():
        raise SystemExit("experiments.discovery: --set: results/discovery holds the env defaults' study; "
                         "write an override's study elsewhere (--out)")
    out.mkdir(parents=True, exist_ok=True)
    tag = "".join(f"-{k}={v}" for k, v in sorted(overrides.items()))
    if args.from_runs:
        for env in envs:
            runs = Path("data/discovery") / env / args.profile / f"runs{tag}" / "runs"
            rows = [json.loads(f.read_text()) for f in sorted(runs.glob("*.json"))]
            for r in rows:        # runs written before rows named their expert: read the dataset's
                if not r.get("expert"):
                    m = runs.parents[1] / r["obs"] / f"seed{r['seed']}" / f"train-sigma{r['sigma']:.2f}.json"
                    r["expert"] = json.loads(m.read_text()).get("expert_id") if m.exists() else None
            if rows:
                write_csv(out / f"{env}-{args.profile}.csv", rows, CSV_FIELDS)
                truth_figure(env, out)
    elif not args.report:
        for env in envs:
            runs = Path("data/discovery") / env / args.profile / f"runs{tag}"
            settings = dataclasses.replace(settings_for(env).discovery, **overrides) if overrides else None
            rows = sigma_study(env, args.profile, out=runs, obs_modes=args.obs, sigmas=STUDY_SIGMAS,
                               seeds=tuple(range(args.seeds or (5 if args.profile == "paper" else 2))),
                               settings=settings, progress=not args.no_progress)
            write_csv(out / f"{env}-{args.profile}.csv", rows, CSV_FIELDS)
            truth_figure(env, out)
    for t in out.glob("*-*.csv"):
        if t.name.startswith("spearman"):
            continue
        env, profile = t.stem.rsplit("-", 1)
        figure(read_csv(t), env, profile, out)
    print(json.dumps({"report": str(report(out))}))


if __name__ == "__main__":
    main()
