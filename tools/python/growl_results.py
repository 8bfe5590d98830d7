#!/usr/bin/env python3
"""Regenerate docs/growl_results.md: GROWL / iGROWL against the thesis's chapter 5 (Tables 5.1, 5.2,
the negative-injection ablation and the Fig. 5.6 sample-balancing study), both protocols side by side.

Every number comes from the `--checkpoint` files of `sang eval groups --runs N` jobs in docs/runs/
(one JSON line per finished run, so a stopped job resumes with the same command). This script holds
the job list; it only reads the checkpoints unless told to compute:

    cargo build --release -p sang-tools
    python3 tools/python/growl_results.py                      # regenerate the document
    python3 tools/python/growl_results.py --compute [JOB ...]  # run (or resume) jobs first, one at a time

A job with fewer finished runs than planned is reported with its actual run count. Speed figures come
from the criterion benches (`cargo bench -p sang-perception --bench ahc --bench growl`), read from
target/criterion when present. Standard library only.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

RUNS = Path("docs/runs")
PS_SETS = "salsa-ps:test,salsa-cpp,salsa-ps:test+salsa-cpp"
CPPT_SETS = "salsa-cpp:test"
PS = ["--dataset", "salsa-ps", "--split", "test", "--also-test", PS_SETS]
CPPT = ["--dataset", "salsa-cpp", "--train-on", "salsa-cpp", "--ordered-split", "64:372", "--split", "test",
        "--also-test", CPPT_SETS]
CODE = ["--protocol", "thesis-code"]
AL = ["--decoder", "average-linkage"]

# name -> (planned runs, flags). Order is the compute order: the most important numbers first.
JOBS: dict[str, tuple[int, list[str]]] = {
    "ahc-ps": (30, ["--method", "ahc", *PS]),
    "ahc-cppt": (1, ["--method", "ahc", *CPPT]),
    "growl-ps": (30, ["--method", "growl", *AL, *PS]),
    "growl-cppt": (30, ["--method", "growl", *AL, *CPPT]),
    "growl-ps-code": (30, ["--method", "growl", *AL, *CODE, *PS]),
    "growl-cppt-code": (30, ["--method", "growl", *AL, *CODE, *CPPT]),
    "igrowl-ps": (30, ["--method", "igrowl", *AL, *PS]),
    "growlo-ps": (30, ["--method", "growl", *AL, "--no-orientation", *PS]),
    "growl-ps-noneg": (5, ["--method", "growl", *AL, "--no-negative-injection", *PS]),
    "growl-ps-ds25k": (5, ["--method", "growl", *AL, "--downsample", "25000", *PS]),
    "growl-ps-ds50k": (5, ["--method", "growl", *AL, "--downsample", "50000", *PS]),
    "growl-ps-ds60k": (5, ["--method", "growl", *AL, "--downsample", "60000", *PS]),
    "growl-ps-ds65k": (5, ["--method", "growl", *AL, "--downsample", "65000", *PS]),
    "ens2-ps": (5, ["--method", "igrowl", *AL, "--ensemble", "2", *PS]),
    "ens3-ps": (5, ["--method", "igrowl", *AL, "--ensemble", "3", *PS]),
    "igrowl-cppt": (30, ["--method", "igrowl", *AL, *CPPT]),
    "igrowl-ps-code": (10, ["--method", "igrowl", *AL, *CODE, *PS]),
    "ens10-ps": (3, ["--method", "igrowl", *AL, "--ensemble", "10", *PS]),
    "igrowl-cppt-code": (10, ["--method", "igrowl", *AL, *CODE, *CPPT]),
}

# Thesis Table 5.1 / 5.2 (mean F1 %, sigma), for the side-by-side columns.
THESIS = {
    "iGROWL": {"SALSA": (95.1, 3.6), "SALSA-PS": (97.9, 1.6), "SALSA-CPP": (95.4, 4.6), "CPP-T": (96.4, 3.1)},
    "GROWL": {"SALSA": (84.4, 22.5), "SALSA-PS": (91.4, 11.1), "SALSA-CPP": (84.1, 24.1), "CPP-T": (91.2, 8.1)},
    "GCFF": {"SALSA": (59.7, 9.5), "SALSA-PS": (64.7, 12.4), "SALSA-CPP": (59.3, 8.4)},
    "GROWL-O": {"SALSA": (22.5, 39.6), "SALSA-PS": (33.7, 16.5), "SALSA-CPP": (30.9, 41.5)},
}
# Column -> (job suffix, --also-test set)
COLUMNS = {
    "SALSA": ("ps", "salsa-ps:test+salsa-cpp"),
    "SALSA-PS": ("ps", "salsa-ps:test"),
    "SALSA-CPP": ("ps", "salsa-cpp"),
    "CPP-T": ("cppt", "salsa-cpp:test"),
}
# Protocol -> (job variant, decoder/graph/rule). "text" is every number we claim.
PROTOCOLS = {
    "text": ("", "average-linkage/full/gcff"),
    "text-threshold": ("", "threshold/full/gcff"),
    "code": ("-code", "threshold/truth/thesis-code"),
}


# The order jobs were computed in on the shared 2-core machine: every job first to a few runs, the
# most important first, then extended towards its planned count (a job's runs do not depend on --runs).
SCHEDULE: list[tuple[str, int]] = [
    ("ahc-ps", 30), ("ahc-cppt", 1), ("growl-ps", 30), ("growl-cppt", 30),
    ("growl-ps-code", 10), ("growl-cppt-code", 10), ("igrowl-ps", 10), ("growlo-ps", 10),
    ("igrowl-cppt", 10), ("growl-ps-noneg", 3), ("growl-ps-ds25k", 3), ("growl-ps-ds50k", 3),
    ("growl-ps-ds60k", 3), ("growl-ps-ds65k", 3), ("ens2-ps", 3), ("ens3-ps", 3),
    ("igrowl-ps-code", 5), ("igrowl-cppt-code", 5), ("ens10-ps", 2),
    ("igrowl-ps", 30), ("growl-ps-code", 30), ("growl-cppt-code", 30), ("growlo-ps", 30),
    ("igrowl-cppt", 30), ("growl-ps-noneg", 5), ("growl-ps-ds25k", 5), ("growl-ps-ds50k", 5),
    ("growl-ps-ds60k", 5), ("growl-ps-ds65k", 5), ("ens2-ps", 5), ("ens3-ps", 5),
    ("igrowl-ps-code", 10), ("igrowl-cppt-code", 10), ("ens10-ps", 3),
]


def command(sang: str, name: str, runs: int | None = None, jobs: dict | None = None) -> list[str]:
    planned, flags = (jobs or JOBS)[name]
    return [sang, "eval", "groups", *flags, "--runs", str(runs or planned), "--json",
            "--checkpoint", str(RUNS / f"{name}.jsonl")]


def shell(cmd: list[str]) -> str:
    return " ".join(c if c and all(ch.isalnum() or ch in "-_.:/+=," for ch in c) else repr(c) for c in cmd)


def compute(sang: str, names: list[str], jobs: dict | None = None,
            schedule: list[tuple[str, int]] | None = None) -> None:
    """Runs (or resumes) the named jobs, all when none is named, in schedule order; other documents
    (tools/python/groups_cross_venue.py) pass their own job list and schedule."""
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    steps = [(n, r) for n, r in (schedule or SCHEDULE) if not names or n in names]
    for name, runs in steps:
        # A finished step only re-reads its checkpoint (seconds) and rewrites its report.
        cmd = ["nice", "-n", "10", *command(sang, name, runs, jobs)]
        print("$", shell(cmd), file=sys.stderr, flush=True)
        out = subprocess.run(cmd, env=env, capture_output=True, text=True)
        (RUNS / f"{name}.out").write_text(out.stdout)
        if out.returncode != 0:
            sys.exit(f"{name} failed:\n{out.stderr[-2000:]}")


def load(name: str) -> list[dict]:
    path = RUNS / f"{name}.jsonl"
    if not path.exists():
        return []
    runs = {}
    for line in path.read_text().splitlines():
        if line.strip():
            v = json.loads(line)
            runs[v["run"]] = v["result"]
    return [runs[k] for k in sorted(runs)]


def stats(xs: list[float]) -> tuple[float, float, int]:
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not xs:
        return (math.nan, math.nan, 0)
    m = sum(xs) / len(xs)
    s = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else 0.0
    return (m, s, len(xs))


def metric(runs: list[dict], set_: str, label: str, field: str) -> tuple[float, float, int]:
    dec, graph, rule = label.split("/")
    vals = []
    for r in runs:
        for e in r.get("extra", []):
            if e["set"] == set_ and e["decoder"] in (dec, "ahc") and e["graph"] == ("full" if e["decoder"] == "ahc" else graph) and e["rule"] == rule:
                vals.append(e["eval"][field])
    return stats(vals)


def cell(st: tuple[float, float, int], planned: int | None = None, pct: bool = True) -> str:
    m, s, n = st
    if n == 0:
        return "not run"
    k = 100 if pct else 1
    txt = f"{k * m:.1f} ({k * s:.1f})" if pct else f"{m:.3f} ({s:.3f})"
    if planned is not None and n < planned:
        txt += f" [{n} runs]"
    return txt


def method_jobs(method: str) -> dict[str, str]:
    return {"GROWL": "growl", "iGROWL": "igrowl", "GROWL-O": "growlo", "AHC": "ahc"}[method]


def table(methods: list[str], protocols: list[str], field: str = "f1_t23") -> list[str]:
    """Rows per method x protocol, columns of Table 5.1; the thesis's rows only for F1@2/3, the one
    score it reports."""
    cols = list(COLUMNS)
    lines = ["| method | protocol | " + " | ".join(cols) + " |", "| --- | --- |" + " ---: |" * len(cols)]
    for method in methods:
        for proto in protocols:
            if method == "AHC" and proto == "text-threshold":
                continue  # AHC has no link decoder
            variant, label = PROTOCOLS[proto]
            if method == "AHC":
                label = label.replace("threshold", "ahc").replace("average-linkage", "ahc").replace("truth", "full")
            cells = []
            for col, (suffix, set_) in COLUMNS.items():
                name = f"{method_jobs(method)}-{suffix}{variant if method != 'AHC' else ''}"
                if name not in JOBS:
                    cells.append("-")
                    continue
                cells.append(cell(metric(load(name), set_, label, field), JOBS[name][0]))
            shown = "code (F1 rule only: AHC has no graph)" if method == "AHC" and proto == "code" else proto
            lines.append(f"| {method} | {shown} | " + " | ".join(cells) + " |")
        if method in THESIS and field == "f1_t23":
            cells = [f"{THESIS[method][c][0]:.1f} ({THESIS[method][c][1]:.1f})" if c in THESIS[method] else "-" for c in cols]
            lines.append(f"| {method} | **thesis** | " + " | ".join(cells) + " |")
    return lines


BENCHES = [
    ("AHC, shipped default (centroid, cut 1.0, o-space)", "ahc_detect/tuned_default"),
    ("AHC, thesis (average, CH)", "ahc_detect/thesis_average_ch"),
    ("GROWL, threshold", "growl_detect/growl_threshold"),
    ("GROWL, average linkage", "growl_detect/growl_average-linkage"),
    ("iGROWL, threshold", "growl_detect/igrowl_threshold"),
    ("iGROWL, average linkage", "growl_detect/igrowl_average-linkage"),
    ("graph features alone (shared by members)", "growl_detect/graph"),
]


def bench_us() -> list[str]:
    root = Path(os.environ.get("CARGO_TARGET_DIR", "target")) / "criterion"
    if not root.exists():
        return [f"(no criterion results under {root}; run the benches)"]
    lines = ["| detector | 6 people | 18 people | 64 people |", "| --- | ---: | ---: | ---: |"]
    for label, bench in BENCHES:
        cells = []
        for n in (6, 18, 64):
            est = root / bench / str(n) / "new" / "estimates.json"
            if est.exists():
                e = json.loads(est.read_text())
                cells.append(f"{e['median']['point_estimate'] / 1000.0:.1f}")
            else:
                cells.append("-")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Median µs per frame (criterion `median` point estimate)."]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sang", default=os.path.join(os.environ.get("CARGO_TARGET_DIR", "target"), "release", "sang"))
    ap.add_argument("--out", type=Path, default=Path("docs/growl_results.md"))
    ap.add_argument("--compute", nargs="*", metavar="JOB",
                    help="first run (or resume) these jobs, all when none named, in SCHEDULE order")
    args = ap.parse_args()
    if args.compute is not None:
        compute(args.sang, args.compute)
    Path(args.out).write_text("\n".join(document(args.sang)) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)


def ablation_rows(jobs: list[tuple[str, str]], cols: list[str]) -> list[str]:
    """Rows of thesis-text F1@2/3 for variant jobs, with the mean over the columns (the thesis's
    Fig. 5.6 reports means across test sets)."""
    lines = ["| variant | job | " + " | ".join(cols) + " | mean over sets |", "| --- | --- |" + " ---: |" * (len(cols) + 1)]
    for label, name in jobs:
        runs = load(name)
        sts = [metric(runs, COLUMNS[c][1], PROTOCOLS["text"][1], "f1_t23") for c in cols]
        ms = [m for m, _, n in sts if n]
        ss = [s for _, s, n in sts if n]
        mean = f"{100 * sum(ms) / len(ms):.1f} ({100 * sum(ss) / len(ss):.1f})" if ms else "not run"
        lines.append(f"| {label} | `{name}` | " + " | ".join(cell(st, JOBS[name][0]) for st in sts) + f" | {mean} |")
    return lines


def decomposition(name: str) -> list[str]:
    runs = load(name)
    lines = [
        f"`{name}` ({len(runs)} runs), SALSA-PS test and SALSA-CPP, F1@2/3 mean (σ) in %:",
        "",
        "| decoder | test graph | F1 rule | SALSA-PS | SALSA-CPP |",
        "| --- | --- | --- | ---: | ---: |",
    ]
    for dec in ["threshold", "average-linkage"]:
        for graph in ["full", "truth"]:
            for rule in ["gcff", "thesis-code"]:
                label = f"{dec}/{graph}/{rule}"
                ps = cell(metric(runs, "salsa-ps:test", label, "f1_t23"))
                cpp = cell(metric(runs, "salsa-cpp", label, "f1_t23"))
                g = "full" if graph == "full" else "**truth (leak)**"
                lines.append(f"| {dec} | {g} | {rule} | {ps} | {cpp} |")
    return lines


def pct(name: str, col: str, proto: str = "text") -> str:
    """One Table 5.1 cell as text, for the summary."""
    suffix, set_ = COLUMNS[col]
    return cell(metric(load(name), set_, PROTOCOLS[proto][1], "f1_t23"), JOBS[name][0])


# Issue 3's reference figures (F1@2/3): original GCFF on all frames; our best AHC on each test split
# (docs/ahc_results.md, tuned on that dataset's own training split, seed 0).
GCFF_ALL = {"SALSA-PS": 0.885, "SALSA-CPP": 0.669}
BEST_AHC = {"SALSA-PS": 0.911, "SALSA-CPP": 0.821}


def summary() -> list[str]:
    L = ["## Summary against issue 3's targets", ""]
    for method, ps, cppt in [("GROWL", "growl-ps", "growl-cppt"), ("iGROWL", "igrowl-ps", "igrowl-cppt")]:
        L.append(
            f"- {method}, text protocol (average linkage): SALSA-PS {pct(ps, 'SALSA-PS')}, SALSA-CPP "
            f"{pct(ps, 'SALSA-CPP')}, SALSA {pct(ps, 'SALSA')}, CPP-T {pct(cppt, 'CPP-T')}; "
            f"code protocol (leaks): SALSA-PS {pct(ps + '-code', 'SALSA-PS', 'code')}, SALSA-CPP "
            f"{pct(ps + '-code', 'SALSA-CPP', 'code')}, SALSA {pct(ps + '-code', 'SALSA', 'code')}, CPP-T "
            f"{pct(cppt + '-code', 'CPP-T', 'code')}."
        )
    L.append("")
    L.append("| target (text protocol unless noted) | GROWL | iGROWL | met? |")
    L.append("| --- | ---: | ---: | --- |")

    def val(name: str, col: str, proto: str = "text") -> tuple[float, float, int]:
        return metric(load(name), COLUMNS[col][1], PROTOCOLS[proto][1], "f1_t23")

    def job(method: str, col: str) -> str:
        return f"{method.lower()}-{COLUMNS[col][0]}"

    for col, goal in [("SALSA-PS", 0.90), ("SALSA-CPP", 0.90)]:
        g, i = val(job("GROWL", col), col), val(job("iGROWL", col), col)
        met = all(n and m >= goal for m, _, n in (g, i))
        L.append(f"| {col} F1@2/3 ≥ {goal:.2f} | {g[0]:.3f} | {i[0]:.3f} | {'yes' if met else '**no**'} |")
        for ref, what in [(GCFF_ALL, "original GCFF on all frames"), (BEST_AHC, "best AHC (own-set tuned, test split)")]:
            met = all(n and m > ref[col] for m, _, n in (g, i))
            L.append(f"| {col}: beat {what} ({ref[col]:.3f}) | {g[0]:.3f} | {i[0]:.3f} | {'yes' if met else '**no**'} |")
    for col in COLUMNS:
        g, i = val(job("GROWL", col), col), val(job("iGROWL", col), col)
        tg, ti = THESIS["GROWL"][col][1], THESIS["iGROWL"][col][1]
        met = g[2] and i[2] and 100 * g[1] < tg and 100 * i[1] < ti
        L.append(f"| {col}: σ below the thesis's ({tg} / {ti}) | {100 * g[1]:.1f} | {100 * i[1]:.1f} | {'yes' if met else '**no**'} |")
    for col in COLUMNS:
        name_g, name_i = job("GROWL", col) + "-code", job("iGROWL", col) + "-code"
        g, i = val(name_g, col, "code"), val(name_i, col, "code")
        dg = 100 * g[0] - THESIS["GROWL"][col][0] if g[2] else math.nan
        di = 100 * i[0] - THESIS["iGROWL"][col][0] if i[2] else math.nan
        fmt = lambda d: "not run" if math.isnan(d) else f"{d:+.1f}"  # noqa: E731
        verdict = "not run" if math.isnan(dg) or math.isnan(di) else ("yes" if abs(dg) <= 5 and abs(di) <= 5 else "**no**")
        L.append(f"| {col}, code protocol: points from the thesis (within 5?) | {fmt(dg)} | {fmt(di)} | {verdict} |")
    L += [
        "",
        "CocktailParty (target 0.93) is not a Table 5.1 column; the shipped iGROWL scores 0.31 there",
        "(README): a model trained on SALSA-PS does not transfer to that six-person room.",
        "",
    ]
    return L


def document(sang: str) -> list[str]:
    cmds = "\n".join(f"{n}: {shell(command('sang', n))}" for n in JOBS)
    done = ", ".join(f"`{n}` {len(load(n))}/{JOBS[n][0]}" for n in JOBS)
    L = [
        "# GROWL and iGROWL against the thesis (chapter 5)",
        "",
        "Generated by `python3 tools/python/growl_results.py` from the `--checkpoint` files in `docs/runs/`",
        "(one line per finished run of `sang eval groups --runs N`). Cells are mean F1 (σ) in % over the runs;",
        "`[n runs]` marks a job that finished fewer runs than planned. Runs finished: " + done + ".",
        "",
        *summary(),
        "## What each column trains and tests on (thesis §5.4.1, Table 5.1)",
        "",
        "- **SALSA-PS**: train on a random 60 % of the annotated SALSA-PS frames (386 of 644), test on the other",
        "  40 % (258). Run r uses split seed r, so every run retrains on a fresh shuffle.",
        "- **SALSA-CPP**: the same PS-trained model, tested on *all* 499 annotated SALSA-CPP frames (nothing",
        "  of CPP is seen in training).",
        "- **SALSA**: the same model on SALSA as a whole that it has not seen: the PS test part plus all of",
        "  CPP (757 frames, scored as one set: per-frame precision and recall averaged over all 757).",
        "- **CPP-T** (Thompson et al.): train on the last 372 annotated SALSA-CPP frames, test on the first 64;",
        "  the split is fixed, so its 30 runs differ only in the training seed (initialisation, batch order,",
        "  folds, augmentation). The 63 frames in between are unused, as in Thompson et al.",
        "- **AHC** is the shipped default (`--linkage centroid --select cut=1 --features ospace --stride 0.6`),",
        "  tuned once on the training parts (seed 0) of the four real sets (`docs/ahc_results.md`), so its CPP",
        "  and SALSA cells include frames it was tuned on; its σ comes from the PS test split only.",
        "",
        "Recipe of every retrained model: the shipped one (`models/README.md`): head orientation, rotation",
        "augmentation, 100 epochs, Adam 1e-3, 8 frames per step; GROWL 1 member, iGROWL the 5-fold ensemble.",
        "",
        "## Two protocols",
        "",
        "- **text** (every number we claim): the thesis text. Fully connected test graphs, nothing from the",
        "  ground truth at test time; the benchmark's GCFF-exact F1 (a group is found when",
        "  |gt ∩ det| / max(|gt|, |det|) ≥ 2/3; precision and recall averaged over frames, then F1).",
        "  Decoder: average linkage on 1 − p (ours, `text`) and the thesis's threshold + connected components",
        "  (`text-threshold`).",
        "- **code** — **LEAKS GROUND TRUTH**, only to show where the published numbers come from: the",
        "  authors' published script as issue 3 describes it. Test-time node embeddings by message passing",
        "  over the ground-truth same-group edges (the link predictor still scores every pair), its F1 (a",
        "  detected group is correct when it holds ≥ 2/3 of a ground-truth group whatever extra people it",
        "  contains; per-frame F1 averaged), the thesis's threshold decoder. *Inferred:* the models of this",
        "  protocol are trained with messages along ground-truth edges too (`--train-messages truth`, the",
        "  DGL link-prediction pattern), so that training and test graphs match; groups of one are dropped",
        "  and empty frames scored as GCFF does.",
        "",
        "## Table 5.1: F1@2/3",
        "",
        *table(["AHC", "GROWL", "iGROWL"], ["text", "text-threshold", "code"]),
        f"| GCFF | **thesis** | " + " | ".join(f"{THESIS['GCFF'][c][0]:.1f} ({THESIS['GCFF'][c][1]:.1f})" if c in THESIS['GCFF'] else "-" for c in COLUMNS) + " |",
        "",
        "## F1@1 and GTM (text protocol)",
        "",
        "F1@1 (exact match):",
        "",
        *table(["AHC", "GROWL", "iGROWL"], ["text", "text-threshold"], "f1_t1"),
        "",
        "GTM (area under F1(T) for T in [1/2, 1], normalised):",
        "",
        *table(["AHC", "GROWL", "iGROWL"], ["text", "text-threshold"], "gtm"),
        "",
        "The thesis reports neither F1@1 nor GTM.",
        "",
        "## Where the published numbers come from: test graph × F1 rule",
        "",
        "Every run of a job scores its model under all four combinations, so the two leaks can be told apart.",
        "",
        *decomposition("growl-ps"),
        "",
        *decomposition("growl-ps-code"),
        "",
        "## Table 5.2: GROWL without orientation (GROWL-O)",
        "",
        "GROWL-O zeroes the orientation in the node features *and* the effort angle (position only; the",
        "thesis says it dropped orientation from the node embeddings, and the effort angle is orientation).",
        "",
        *table(["GROWL-O", "GROWL"], ["text", "text-threshold"]),
        "",
        "## Negative injection ablation and sample balancing (Fig. 5.6)",
        "",
        "Text protocol, average-linkage decoder, PS-trained; CPP-T is not run for these variants. x counts",
        "directed edges as the thesis does (S_n − S_p < x); the k-fold ensembles vote by the rounded mean of",
        "the members' binary labels (ties: no edge).",
        "",
        *ablation_rows([
            ("GROWL (no balancing)", "growl-ps"),
            ("no negative injection", "growl-ps-noneg"),
            ("downsample x = 25k", "growl-ps-ds25k"),
            ("downsample x = 50k", "growl-ps-ds50k"),
            ("downsample x = 60k", "growl-ps-ds60k"),
            ("downsample x = 65k", "growl-ps-ds65k"),
            ("ensemble k = 2", "ens2-ps"),
            ("ensemble k = 3", "ens3-ps"),
            ("ensemble k = 5 (iGROWL)", "igrowl-ps"),
            ("ensemble k = 10", "ens10-ps"),
        ], ["SALSA", "SALSA-PS", "SALSA-CPP"]),
        "",
        "The thesis (Fig. 5.6) reports x = 25k as the best downsampling (mean F1 56.3 %, mean σ 41.9 over its",
        "test sets) and the 5-fold ensemble as best overall (+7.38 points F1 and −11.7 σ over GROWL).",
        "",
        "## Inference time per frame",
        "",
        "Criterion benches on crowd-like frames (`cargo bench -p sang-perception --bench ahc --bench growl`),",
        "shipped GROWL/iGROWL weights, one thread. Measured on the shared 2-core machine while other jobs ran,",
        "so these are upper bounds.",
        "",
        *bench_us(),
        "",
        "## Commands",
        "",
        "Each job is `sang eval groups ... --runs N --json --checkpoint docs/runs/<job>.jsonl`; rerunning the",
        "same command resumes a stopped job (`python3 tools/python/growl_results.py --compute JOB`).",
        "",
        "```",
        cmds,
        "```",
    ]
    return L


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
