#!/usr/bin/env python3
"""Time the Python equivalent of sang's `AhcDetector::detect`, to compare with `cargo bench --bench ahc`.

What detect does per frame: build the AHC tree of the people's positions, score every K in 2..=N-1 with
the Calinski-Harabasz index, keep the best. Two Python versions of that are timed:

* ``sklearn_refit``: ``AgglomerativeClustering(n_clusters=K, linkage=L).fit(X)`` and
  ``calinski_harabasz_score`` for every K (how the thesis-style pipeline is usually written);
* ``scipy_once``: one ``scipy.cluster.hierarchy.linkage`` and ``cut_tree`` for all K, then
  ``calinski_harabasz_score`` for every K (the fastest straightforward Python).

Frames follow the same recipe as perception/benches/ahc.rs (people in a 14 m x 9 m room, groups of 1-5
on a 0.35-0.8 m circle), drawn from numpy's generator, so the layouts are alike but not identical.

Usage (from the workspace root):

    cargo bench -p sang-perception --bench ahc            # optional, for the comparison
    python3 tools/python/bench_sklearn.py [--frames 16] [--criterion-dir target/criterion]

Prints one line per configuration and size, then one JSON object on the last line: microseconds per
frame for each variant, and when criterion results are found, the Rust figures and speed-ups.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
import scipy
import sklearn
from scipy.cluster.hierarchy import cut_tree, linkage
from sklearn.cluster import AgglomerativeClustering
from sklearn.metrics import calinski_harabasz_score

SIZES = [6, 18, 64]
CONFIGS = {"thesis_average_ch": "average", "ward_ch": "ward"}  # names as in perception/benches/ahc.rs


def crowd_frame(rng: np.random.Generator, n: int) -> np.ndarray:
    pts = []
    while len(pts) < n:
        size = int(rng.choice([1, 1, 2, 2, 3, 3, 4, 5]))
        centre = rng.uniform([0.0, 0.0], [14.0, 9.0])
        radius, phase = rng.uniform(0.35, 0.8), rng.uniform(0.0, 6.3)
        for m in range(size):
            if len(pts) == n:
                break
            a = phase + 2.0 * np.pi * m / size + rng.normal(0.0, 0.2)
            r = 0.0 if size == 1 else radius
            pts.append(centre + r * np.array([np.cos(a), np.sin(a)]) + rng.normal(0.0, 0.06, 2))
    # Positions travel as f32 in a sang Frame.
    return np.array(pts, dtype=np.float32).astype(np.float64)


def best_k_refit(X: np.ndarray, method: str) -> np.ndarray:
    best, labels = -np.inf, None
    for k in range(2, len(X)):
        lab = AgglomerativeClustering(n_clusters=k, linkage=method).fit(X).labels_
        s = calinski_harabasz_score(X, lab)
        if s > best:
            best, labels = s, lab
    return labels


def best_k_once(X: np.ndarray, method: str) -> np.ndarray:
    n = len(X)
    cuts = cut_tree(linkage(X, method=method), n_clusters=list(range(2, n)))
    best, labels = -np.inf, None
    for j in range(cuts.shape[1]):
        s = calinski_harabasz_score(X, cuts[:, j])
        if s > best:
            best, labels = s, cuts[:, j]
    return labels


def time_per_frame(fn, frames: list[np.ndarray], method: str) -> float:
    fn(frames[0], method)  # warm caches and lazy imports
    t0 = time.perf_counter()
    for X in frames:
        fn(X, method)
    return (time.perf_counter() - t0) / len(frames) * 1e6


def rust_us(criterion_dir: Path, config: str, n: int) -> float | None:
    est = criterion_dir / "ahc_detect" / config / str(n) / "new" / "estimates.json"
    if not est.exists():
        return None
    return json.loads(est.read_text())["mean"]["point_estimate"] / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=16, help="frames per size (default 16)")
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--criterion-dir", type=Path, default=Path("target/criterion"))
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # sklearn's "partial build of the tree" notice

    rng = np.random.default_rng(args.seed)
    frames = {n: [crowd_frame(rng, n) for _ in range(args.frames)] for n in SIZES}
    out: dict = {"unit": "us_per_frame", "frames": args.frames,
                 "versions": {"numpy": np.__version__, "scipy": scipy.__version__, "sklearn": sklearn.__version__},
                 "sklearn_refit": {}, "scipy_once": {}, "rust": {}, "speedup_vs_sklearn_refit": {},
                 "speedup_vs_scipy_once": {}}
    for config, method in CONFIGS.items():
        for key in ("sklearn_refit", "scipy_once", "rust", "speedup_vs_sklearn_refit", "speedup_vs_scipy_once"):
            out[key][config] = {}
        for n in SIZES:
            refit = time_per_frame(best_k_refit, frames[n], method)
            once = time_per_frame(best_k_once, frames[n], method)
            out["sklearn_refit"][config][str(n)] = round(refit, 1)
            out["scipy_once"][config][str(n)] = round(once, 1)
            line = f"{config:8} ({method:7}+CH) n={n:2}: sklearn refit {refit:10.1f} us/frame, scipy once {once:9.1f}"
            rust = rust_us(args.criterion_dir, config, n)
            if rust is not None:
                out["rust"][config][str(n)] = round(rust, 2)
                out["speedup_vs_sklearn_refit"][config][str(n)] = round(refit / rust, 1)
                out["speedup_vs_scipy_once"][config][str(n)] = round(once / rust, 1)
                line += f", rust {rust:8.2f} ({refit / rust:.0f}x / {once / rust:.0f}x faster)"
            print(line, flush=True)
    print(json.dumps(out, separators=(",", ":")))


if __name__ == "__main__":
    main()
