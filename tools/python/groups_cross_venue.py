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
OSP = [*LOVO, "--method", "ospace"]
job("lovo-ospace-metric", 1, [*OSP, "--stride-scale", "metric"], "O-space votes, tuned on the other venues",
    "each person votes for an o-space centre a stride ahead; groups minimise distance + a cost per group, "
    "with visibility; stride, label cost, visibility and orientation searched (900 configurations) in metres")
job("lovo-ospace-spacing", 1, [*OSP, "--stride-scale", "spacing"], "O-space votes, stride in frame spacings",
    "the same search with stride, visibility and the root of the label cost in multiples of the frame's "
    "median nearest-neighbour distance (per-frame scale normalisation)")
job("lovo-ospace", 1, OSP, "O-space votes, either scale", "both searches together; each fold keeps the better on its training venues")
job("lovo-growl", 1, [*LOVO, "--method", "growl", *AL], "GROWL", "the shipped recipe, trained on the other venues")
job("lovo-growl-syn", 2, [*LOVO, "--method", "growl", *AL, *SYN], "GROWL + generated scenes",
    "+ 400 generated reception scenes (the default crowd configuration)")
job("lovo-growl-synv", 2, [*LOVO, "--method", "growl", *AL, *SYNV], "GROWL + generated venues",
    "+ 400 scenes from 16 generated venues (spacing x0.6-1.2, density, crowd size, people alone, noise)")
job("lovo-growl-scale", 1, [*LOVO, "--method", "growl", *AL, "--augment-scale", "1.3"], "GROWL, scale augmentation",
    "every training frame stretched by a fresh factor in [1/1.3, 1.3] each epoch")
job("lovo-growl-ns", 1, [*LOVO, "--method", "growl", *AL, *NS], "GROWL, frames at one spacing",
    "every frame stretched to a median nearest-neighbour distance of 0.7 m (training and test)")
job("lovo-growl-spacing", 1, [*LOVO, "--method", "growl", *AL, "--spacing-normalised"],
    "GROWL, spacing edge feature", "first edge feature: distance over the median nearest-neighbour distance, not over the RMS spread")
job("lovo-growl-spacing-synv", 1, [*LOVO, "--method", "growl", *AL, "--spacing-normalised", *SYNV],
    "GROWL, spacing edge feature + generated venues", "the two changes that helped CocktailParty most, together")
job("lovo-growl-spacing-synv-ospace", 1, [*LOVO, "--method", "growl", *AL, "--spacing-normalised", *SYNV,
    "--ospace-blend", "0.3", "--stride-scale", "metric"], "GROWL, spacing + generated venues, blended with o-space",
    "link probability 0.7 p + 0.3 x (o-space co-membership, o-space tuned on the training venues); weight fixed beforehand")
job("lovo-growl-spacing-synv-ospace-spacing", 1, [*LOVO, "--method", "growl", *AL, "--spacing-normalised", *SYNV,
    "--ospace-blend", "0.3", "--stride-scale", "spacing"], "GROWL, spacing + generated venues, blended with o-space in spacings",
    "the row above with the o-space detector's strides in frame spacings (the better o-space row alone)")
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
        f"**{label}** (`{best}`)" + (
            "; within 2 points of it: " + ", ".join(f"`{n}` ({100 * m[n]:.1f})" for n in m if n != best and m[best] - m[n] < 0.02)
            + ": the trained rows among them vary more than that between training seeds (below), so the"
            " ranking among them is not established; the o-space rows are deterministic (no training seed)." if any(n != best and m[best] - m[n] < 0.02 for n in m) else "."),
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
    base = {"lovo-ospace-spacing": "lovo-ospace-metric", "lovo-ospace": "lovo-ospace-metric",
            "lovo-ahc-ns": "lovo-ahc", "lovo-ahc-synv": "lovo-ahc", "lovo-growl-spacing-synv": "lovo-growl-synv",
            "lovo-igrowl-spacing-synv": "lovo-growl-spacing-synv",
            "lovo-growl-spacing-synv-ospace": "lovo-growl-spacing-synv"}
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


ROBUSTNESS = RUNS / "robustness.out"


def compute_robustness(sang: str) -> None:
    """F1 against added noise for the shipped iGROWL and the default AHC (seconds)."""
    import subprocess
    out = subprocess.run(["nice", "-n", "10", sang, "eval", "robustness", "--out-prefix", "docs/groups_robustness",
                          "--json"], capture_output=True, text=True, check=True)
    ROBUSTNESS.write_text(out.stdout)


def robustness() -> list[str]:
    if not ROBUSTNESS.exists():
        return ["Not run (`python3 tools/python/groups_cross_venue.py --compute robustness`)."]
    import json
    v = json.loads(ROBUSTNESS.read_text().splitlines()[-1])
    lines = [
        f"`sang eval robustness` (seeded Gaussian noise, seed 0): mean F1@2/3 over the four venues, every",
        f"frame, for **{v['learnt']}** (blue) and **AHC `{v['ahc']}`** (orange), the detectors shipped",
        "today. Neither is a held-out figure: the shipped iGROWL learnt from 60 % of SALSA-PS and the",
        "default AHC was tuned on the training parts of all four venues; the curves show how each degrades",
        "with noise, not how it transfers.",
        "",
        "![F1 against orientation noise](groups_robustness-orientation.png)",
        "![F1 against position noise](groups_robustness-position.png)",
        "",
    ]
    for kind, unit in [("orientation", "deg"), ("position", "cm")]:
        k = v[kind]
        lines += [f"| {kind} noise ({unit}) | " + " | ".join(f"{x:g}" for x in k["levels"]) + " |",
                  "| --- |" + " ---: |" * len(k["levels"]),
                  "| learnt | " + " | ".join(f"{100 * x:.1f}" for x in k["learnt"]) + " |",
                  "| AHC | " + " | ".join(f"{100 * x:.1f}" for x in k["ahc"]) + " |", ""]
    return lines


FINDINGS = [
    "- **Generated scenes are what transfers.** GROWL trained on three real venues alone fails at",
    "  CocktailParty (6 people a frame) and loses at SALSA-PS: most real training frames hold 18 people, so",
    "  the features scaled by the frame's spread (positions, the first edge feature) mean something else",
    "  in a small room. Adding 400 generated scenes (6-24 people) lifts the mean most of all the changes",
    "  tried; generated *venues* (crowd size, density, people alone, noise and spacing drawn per venue)",
    "  do about as well as one crowd configuration.",
    "- **One seed is not enough to rank the variants.** SEED_SPREAD Differences of a",
    "  few points between single-seed rows are within that spread; only the gains from generated scenes",
    "  (+11 to +12 points) and the CocktailParty collapse without them are clearly above it.",
    "- **The spacing edge feature** (distance over the median nearest-neighbour distance instead of over",
    "  the RMS spread) helps CocktailParty, alone and with generated venues, but costs SALSA-PS, and",
    "  its mean gain is within the seed spread: not kept as the default recipe.",
    "- **Scale augmentation** and **stretching every frame to one spacing** change little or hurt: the",
    "  venues' spacings (median distance to the nearest group member 0.60-0.74 m) differ less than their",
    "  crowd sizes (6-18 people), and metric distance is a useful cue at every venue.",
    "- **AHC tuned on the other venues** picks a different linkage, cut and stride for every fold and",
    "  stays below GCFF with one fixed parameter set on the mean; adding generated venues as a tuning",
    "  set (`lovo-ahc-synv`), AHC on frames at one spacing (`lovo-ahc-ns`) and the iGROWL ensemble",
    "  (`lovo-igrowl-spacing-synv`) are listed as jobs but were not run in this session.",
    "- **O-space votes** (`lovo-ospace-metric`, `sang eval groups --method ospace`): geometry, no learning;",
    "  per fold the stride, label cost, visibility radius and orientation are searched (900",
    "  configurations) on the training venues only. Mean 79.5, the best row so far and above GCFF with",
    "  one fixed set (76.8), with no learnt part: SALSA-PS 89.8 (above GCFF fixed 88.3 and tuned 88.5,",
    "  where every learnt row stays below 73), SALSA-CPP 76.7 (GCFF fixed 68.8), Synth 84.2 (GCFF fixed",
    "  63.2, but the learnt rows reach 92-98.5); CocktailParty 67.4 stays far below GCFF fixed (86.9),",
    "  so it is above GCFF fixed on 3 of the 4 venues and above GCFF tuned on SALSA-PS only. Every fold",
    "  chose stride 0.6-0.7 m and visibility 0.15 m; the label cost (0.64-1.44 m^2) is what moves.",
    "- **Per-frame spacing** (`lovo-ospace-spacing`: stride, visibility and the root of the label cost in",
    "  the frame's median nearest-neighbour distances) helps: mean 80.9 against 79.5, CocktailParty",
    "  +2.4 and Synth +5.7, SALSA-PS -1.1 and SALSA-CPP -1.6. Every fold chose stride 1.0 spacing,",
    "  visibility 0.4 and (3 of 4) the largest label cost of the grid: visibility and label cost sit at",
    "  the grid's edge, so a wider grid may do better. Choosing the scale per fold on the training",
    "  venues (`lovo-ospace`, both searches together) picks metric strides in every fold, so it equals",
    "  `lovo-ospace-metric` (79.5): the training venues do not tell which scale transfers.",
    "- **GROWL links blended with o-space co-membership** (`lovo-growl-spacing-synv-ospace`: a pair's",
    "  link probability becomes 0.7 p + 0.3 x, x = 1 where the o-space detector, tuned on the training",
    "  venues with metric strides, puts the pair in one group; the weight was fixed before the run):",
    "  mean 81.4, the highest row, +5.3 points on the GROWL it blends (SALSA-PS +17.9, CocktailParty",
    "  +5.1, SALSA-CPP -1.5, Synth -0.2) and +1.9 on the o-space votes alone (SALSA-PS -10.9,",
    "  CocktailParty +5.2, Synth +14.1): each side mends the other's worst venue. Its lowest venue,",
    "  CocktailParty 72.6, is the best lowest venue so far and still 14 points below GCFF with one fixed",
    "  set. The difference from `lovo-ospace-spacing` (80.9) is within the training-seed spread. About",
    "  82 us a frame on the mean of the venues, most of it the o-space search. Blending the o-space",
    "  detector with strides in frame spacings instead (`lovo-growl-spacing-synv-ospace-spacing`, the",
    "  better o-space row alone) gives less: mean 80.2 (SALSA-PS 77.3, SALSA-CPP 76.6, CocktailParty",
    "  71.5, Synth 95.2), so the metric blend stays the best row.",
    "- **Not reached:** none of issue 20's targets; the best row is listed above with its per-venue gaps.",
    "  Not tried yet: o-space evidence inside GROWL (an o-space edge feature, or the AHC o-space",
    "  distance blended into the decoder), ensembles with one member per training venue, groups of 7-8",
    "  in the generator.",
]


def seed_spread(name: str = "lovo-growl-synv") -> str:
    """How far one job's folds and mean moved between its training seeds, from its checkpoint."""
    runs = load(name)
    per_seed = [runs[k:k + len(VENUES)] for k in range(0, len(runs), len(VENUES))]
    per_seed = [s for s in per_seed if len(s) == len(VENUES)]
    if len(per_seed) < 2:
        return f"`{name}` has one seed so far."
    means = [sum(r["eval"]["f1_t23"] for r in s) / len(s) for s in per_seed]
    moves = {r0["venue"]: max(abs(s[i]["eval"]["f1_t23"] - r0["eval"]["f1_t23"]) for s in per_seed)
             for i, r0 in enumerate(per_seed[0])}
    worst = max(moves, key=moves.get)
    return (f"`{name}` ran with {len(per_seed)} training seeds: its {VENUES[worst][0]} fold moved by "
            f"{100 * moves[worst]:.1f} points between them, its mean by {100 * (max(means) - min(means)):.1f}.")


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
        "What the table says:",
        "",
        *[line.replace("SEED_SPREAD", seed_spread()) for line in FINDINGS],
        "",
        "## Robustness to measurement noise",
        "",
        *robustness(),
        "## What each fold learnt from (AHC and o-space: the configuration it chose)",
        "",
        *folds("lovo-ahc"),
        *folds("lovo-ospace-metric"),
        *folds("lovo-ospace-spacing"),
        *folds("lovo-ospace"),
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
        # `robustness` is no eval-groups job: it rewrites the PNGs and docs/runs/robustness.out.
        jobs = [n for n in args.compute if n != "robustness"]
        if jobs or not args.compute:
            compute(args.sang, jobs, JOBS, SCHEDULE)
        if not args.compute or "robustness" in args.compute:
            compute_robustness(args.sang)
    Path(args.out).write_text("\n".join(document()) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
