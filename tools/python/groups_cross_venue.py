#!/usr/bin/env python3
"""Regenerate docs/groups_cross_venue.md: group detection at a venue it has never seen (issue 20).

Every number comes from `--checkpoint` files in docs/runs/, one JSON line per finished fold of
`sang eval groups --protocol leave-one-venue-out` (or per scored GCFF prediction file), exactly as
docs/growl_results.md is built by tools/python/growl_results.py, whose job runner and readers this
script reuses. It only reads checkpoints unless told to compute:

    cargo build --release -p sang-tools
    python3 tools/python/groups_cross_venue.py                      # regenerate the document
    python3 tools/python/groups_cross_venue.py --compute [JOB ...]  # run (or resume) jobs first

A job with fewer finished folds than planned is reported with what it has. Standard library only.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from growl_results import RUNS, cell, command, compute, load, shell, stats  # noqa: E402

# Venue label in the checkpoints (the dataset argument) -> column title, GCFF reference file stem.
VENUES = {
    "salsa-ps": ("SALSA-PS", "salsa_ps"),
    "salsa-cpp": ("SALSA-CPP", "salsa_cpp"),
    "cocktail-party": ("CocktailParty", "cocktail_party"),
    "synth": ("Synth", "synth"),
}
GCFF_DIR = os.path.join(os.environ.get("SANG_DATA", "../shared/datasets"), "gcff_reference")
LOVO = ["--protocol", "leave-one-venue-out"]
AL = ["--decoder", "average-linkage"]
SYN = ["--synthetic", "synthetic:1000:400"]
SYNV = ["--synthetic", "synthetic-venues:1000:400"]

# name -> (planned runs per venue, flags, row label, what the variant changes). Order: report order.
JOBS: dict[str, tuple[int, list[str]]] = {}
ROWS: list[tuple[str, str, str]] = []


def job(name: str, runs: int, flags: list[str], label: str, what: str) -> None:
    JOBS[name] = (runs, flags)
    ROWS.append((name, label, what))


NS = ["--normalise-spacing", "0.7"]
job("lovo-ahc", 1, [*LOVO, "--method", "ahc"], "AHC, tuned on the other venues",
    "grid search (15,498 configurations) on the other three venues, each weighted equally")
job("lovo-ahc-ns", 1, [*LOVO, "--method", "ahc", *NS], "AHC, frames at one spacing",
    "every frame stretched to a median nearest-neighbour distance of 0.7 m before tuning and scoring")
job("lovo-growl", 1, [*LOVO, "--method", "growl", *AL], "GROWL", "the shipped recipe, trained on the other venues")
job("lovo-growl-syn", 1, [*LOVO, "--method", "growl", *AL, *SYN], "GROWL + generated scenes",
    "+ 400 generated reception scenes (the default crowd configuration)")
job("lovo-growl-synv", 1, [*LOVO, "--method", "growl", *AL, *SYNV], "GROWL + generated venues",
    "+ 400 scenes from 16 generated venues (spacing x0.6-1.2, density, crowd size, people alone, noise)")
job("lovo-growl-scale", 1, [*LOVO, "--method", "growl", *AL, "--augment-scale", "1.3"], "GROWL, scale augmentation",
    "every training frame stretched by a fresh factor in [1/1.3, 1.3] each epoch")
job("lovo-growl-ns", 1, [*LOVO, "--method", "growl", *AL, *NS], "GROWL, frames at one spacing",
    "every frame stretched to a median nearest-neighbour distance of 0.7 m (training and test)")
job("lovo-growl-spacing", 1, [*LOVO, "--method", "growl", *AL, "--spacing-normalised"],
    "GROWL, spacing edge feature", "first edge feature: distance over the median nearest-neighbour distance, not over the RMS spread")
job("lovo-growl-spacing-synv", 1, [*LOVO, "--method", "growl", *AL, "--spacing-normalised", *SYNV],
    "GROWL, spacing edge feature + generated venues", "the two changes that helped CocktailParty most, together")
job("lovo-ahc-synv", 1, [*LOVO, "--method", "ahc", *SYNV], "AHC, + generated venues",
    "the same search with the 400 generated-venue scenes as a fourth tuning set")
job("lovo-igrowl-spacing-synv", 1, [*LOVO, "--method", "igrowl", *AL, "--spacing-normalised", *SYNV],
    "iGROWL, spacing edge feature + generated venues", "the 5-fold ensemble of the row above's recipe")

for kind in ["fixed", "tuned"]:
    for v, (_, stem) in VENUES.items():
        JOBS[f"gcff-{kind}-{v}"] = (1, ["--dataset", v, "--predictions", f"{GCFF_DIR}/{kind}/{stem}.jsonl",
                                        "--split", "all"])

# Compute order: GCFF (seconds), then the protocol's baselines, then the variants.
SCHEDULE = [(n, 1) for n in JOBS if n.startswith("gcff-")] + [(n, JOBS[n][0]) for n, _, _ in ROWS]


def venue_runs(name: str) -> dict[str, list[dict]]:
    """The finished folds of a leave-one-venue-out job, by held-out venue."""
    out: dict[str, list[dict]] = {}
    for r in load(name):
        out.setdefault(r.get("venue"), []).append(r)
    return out


def gcff(kind: str, venue: str, field: str) -> tuple[float, float, int]:
    return stats([r["eval"][field] for r in load(f"gcff-{kind}-{venue}")])


def lovo(name: str, venue: str, field: str) -> tuple[float, float, int]:
    return stats([r["eval"][field] for r in venue_runs(name).get(venue, [])])


def row(values: list[tuple[float, float, int]], pct: bool = True) -> tuple[list[str], str]:
    # One run per fold has no spread to show; several show mean (σ) like growl_results.
    cells = [("-" if not v[2] else cell(v, pct=pct) if v[2] > 1 else f"{100 * v[0]:.1f}" if pct else f"{v[0]:.3f}")
             for v in values]
    done = [v[0] for v in values if v[2]]
    mean = "-"
    if len(done) == len(values):
        m = sum(done) / len(done)
        mean = f"**{100 * m:.1f}**" if pct else f"**{m:.3f}**"
    return cells, mean


def table(field: str, pct: bool = True) -> list[str]:
    titles = [t for t, _ in VENUES.values()]
    lines = ["| detector | job | " + " | ".join(titles) + " | mean |", "| --- | --- |" + " ---: |" * (len(titles) + 1)]
    for name, label, _ in ROWS:
        cells, mean = row([lovo(name, v, field) for v in VENUES], pct)
        lines.append(f"| {label} | `{name}` | " + " | ".join(cells) + f" | {mean} |")
    for kind, label in [("fixed", "GCFF, one fixed parameter set"), ("tuned", "GCFF, tuned on each venue (sees it)")]:
        cells, mean = row([gcff(kind, v, field) for v in VENUES], pct)
        lines.append(f"| {label} | `gcff-{kind}-*` | " + " | ".join(cells) + f" | {mean} |")
    return lines


def means() -> dict[str, float]:
    """Mean F1@2/3 over venues of every job with all four folds."""
    out = {}
    for name, _, _ in ROWS:
        vals = [lovo(name, v, "f1_t23") for v in VENUES]
        if all(n for _, _, n in vals):
            out[name] = sum(m for m, _, _ in vals) / len(vals)
    return out


def targets() -> list[str]:
    m = means()
    if not m:
        return ["No job has all four folds yet."]
    best = max(m, key=m.get)
    label = next(lbl for n, lbl, _ in ROWS if n == best)
    f1 = {v: lovo(best, v, "f1_t23")[0] for v in VENUES}
    fixed = {v: gcff("fixed", v, "f1_t23")[0] for v in VENUES}
    tuned = {v: gcff("tuned", v, "f1_t23")[0] for v in VENUES}
    worst = min(f1, key=f1.get)
    above_tuned = [v for v in VENUES if f1[v] > tuned[v]]
    yes = lambda ok: "yes" if ok else "**no**"  # noqa: E731
    return [
        f"Best detector under the protocol (highest mean F1@2/3 over the four held-out venues): "
        f"**{label}** (`{best}`).",
        "",
        "| target | measured | met? |",
        "| --- | --- | --- |",
        f"| >= 0.85 on every held-out venue | lowest {f1[worst]:.3f} ({VENUES[worst][0]}) | {yes(f1[worst] >= 0.85)} |",
        f"| mean >= 0.90 | {m[best]:.3f} | {yes(m[best] >= 0.90)} |",
        "| above GCFF fixed on every venue | " + ", ".join(
            f"{VENUES[v][0]} {f1[v]:.3f} vs {fixed[v]:.3f}" for v in VENUES) + f" | {yes(all(f1[v] > fixed[v] for v in VENUES))} |",
        "| above GCFF tuned on >= 3 of 4 | " + ", ".join(
            f"{VENUES[v][0]} {f1[v]:.3f} vs {tuned[v]:.3f}" for v in VENUES) + f" | {yes(len(above_tuned) >= 3)} ({len(above_tuned)} of 4) |",
    ]


def tried() -> list[str]:
    m = means()
    lines = ["| detector | what changes | mean F1@2/3 | against its baseline |", "| --- | --- | ---: | --- |"]
    base = {"lovo-ahc-ns": "lovo-ahc", "lovo-ahc-synv": "lovo-ahc", "lovo-growl-spacing-synv": "lovo-growl-synv",
            "lovo-igrowl-spacing-synv": "lovo-growl-spacing-synv"}
    for name, label, what in ROWS:
        ref = base.get(name, "lovo-growl" if name.startswith("lovo-growl-") else None)
        val = f"{100 * m[name]:.1f}" if name in m else "not run"
        diff = ""
        if ref and name in m and ref in m:
            diff = f"{100 * (m[name] - m[ref]):+.1f} points against `{ref}`"
        lines.append(f"| {label} | {what} | {val} | {diff} |")
    return lines


def folds(name: str) -> list[str]:
    lines = []
    for v, runs in venue_runs(name).items():
        for r in runs:
            lines.append(f"- held out {v}: learnt from {', '.join(r.get('trained_on', []))}; ran `{r['config_flags']}`")
    return lines


def document() -> list[str]:
    counts = ", ".join(f"`{n}` {sum(len(x) for x in venue_runs(n).values())}/{4 * JOBS[n][0]}" for n, _, _ in ROWS)
    cmds = "\n".join(f"{n}: {shell(command('sang', n, jobs=JOBS))}" for n in JOBS)
    return [
        "# Group detection at a venue it has never seen (leave-one-venue-out)",
        "",
        "Generated by `python3 tools/python/groups_cross_venue.py` from the `--checkpoint` files in",
        "`docs/runs/` (one line per finished fold). Folds finished: " + counts + ".",
        "",
        "## The protocol",
        "",
        "`sang eval groups --protocol leave-one-venue-out` (short `lovo`) holds out each of the four venues",
        "in turn (SALSA-PS, SALSA-CPP, CocktailParty, Synth: `--venues`). AHC is tuned, GROWL and iGROWL are",
        "trained, on every annotated frame of the other three venues (plus generated scenes where a row",
        "says so: `--synthetic`), and the result is scored on **every annotated frame** of the held-out",
        "venue (644, 499, 320 and 100 frames). Before anything learns, each fold is checked for leaks:",
        "no training frame may have the held-out venue's people at the same pairwise distances (to the",
        "centimetre), so a venue loaded twice, renamed or converted is refused (`eval::lovo`, tested).",
        "Training seed 0 (`--seed`; one run per fold unless a job says more), the recipe of the shipped",
        "models (head orientation where measured, rotation augmentation, 100 epochs, Adam 1e-3) and the",
        "average-linkage decoder. F1@2/3 is the GCFF-exact rule (|gt ∩ det| / max(|gt|, |det|) >= 2/3,",
        "precision and recall averaged over frames); GTM the area under F1(T) for T in [1/2, 1]; count MAE",
        "the error in the number of groups of two or more per frame.",
        "",
        "GCFF rows are the original GCFF's predictions (`../shared/datasets/gcff_reference/`, scored with",
        "`--predictions ... --split all`): one fixed parameter set for every venue (the fair comparison for",
        "a venue nobody tuned for), and the parameters tuned for each venue, which has seen it.",
        "",
        "## F1@2/3 (%), every annotated frame of the held-out venue",
        "",
        *table("f1_t23"),
        "",
        "## Against issue 20's targets",
        "",
        *targets(),
        "",
        "## F1@1 (%)",
        "",
        *table("f1_t1"),
        "",
        "## GTM (%)",
        "",
        *table("gtm"),
        "",
        "## Group count MAE (groups per frame)",
        "",
        *table("count_mae", pct=False),
        "",
        "## What was tried, and what each gave",
        "",
        "Each change is measured under the same protocol, against the row it modifies.",
        "",
        *tried(),
        "",
        "## What each fold learnt from (AHC: the configuration it chose)",
        "",
        *folds("lovo-ahc"),
        "",
        "## Commands",
        "",
        "Each job is `sang eval groups ... --runs N --json --checkpoint docs/runs/<job>.jsonl` (`--runs`: runs",
        "per venue under the protocol); rerunning it resumes a stopped job",
        "(`python3 tools/python/groups_cross_venue.py --compute JOB`).",
        "",
        "```",
        cmds,
        "```",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sang", default=os.path.join(os.environ.get("CARGO_TARGET_DIR", "target"), "release", "sang"))
    ap.add_argument("--out", type=Path, default=Path("docs/groups_cross_venue.md"))
    ap.add_argument("--compute", nargs="*", metavar="JOB",
                    help="first run (or resume) these jobs, all when none named, in SCHEDULE order")
    args = ap.parse_args()
    if args.compute is not None:
        compute(args.sang, args.compute, JOBS, SCHEDULE)
    Path(args.out).write_text("\n".join(document()) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
