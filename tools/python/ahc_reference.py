#!/usr/bin/env python3
"""Reference outputs for sang's agglomerative hierarchical clustering (perception/src/ahc.rs).

Regenerate (from the workspace root):

    python3 -m venv tools/python/.venv && tools/python/.venv/bin/pip install -r tools/python/requirements.txt
    tools/python/.venv/bin/python tools/python/ahc_reference.py      # writes perception/tests/fixtures/ahc_reference.json
    cargo test -p sang-perception --test ahc_reference

The output is deterministic for the pinned versions (numpy seed below). For every case it writes:

* ``points``: the input, one row per point;
* ``linkage``: ``scipy.cluster.hierarchy.linkage(points, method)`` rows ``[a, b, height, size]`` for all seven
  methods;
* ``fcluster``: ``fcluster(Z, t, criterion='distance')`` labels, two thresholds per method (midpoints between
  distinct merge heights, so no merge sits on a threshold);
* ``sklearn``: ``AgglomerativeClustering(n_clusters=K, linkage=L).labels_`` for ward/complete/average/single at a
  few K;
* ``scores``: for every admissible K (2..=N-1) of the average-linkage tree cut to K clusters (its first N-K
  merges): the labels, ``calinski_harabasz_score`` and ``davies_bouldin_score``; ``best_k_ch`` / ``best_k_db``
  (highest CH / lowest DB, ties to the smaller K) with the relative gap to the runner-up.

Inputs are snapped to grids (2^-16 m for metric cases, whole pixels and 2^-10 m depth for box cases) so
every product x*y of two coordinates and every sum of them is exact in float64. Why: scikit-learn computes
the Euclidean distances inside ``davies_bouldin_score`` as sqrt(|x|^2 - 2 x.y + |y|^2), whose rounding
leaves up to ~1e-6 of noise where the true distance is 0 (a point to its own singleton centroid) when
|x|^2 and x.y are rounded differently by einsum and BLAS. On the grids both are exact, the noise is gone,
and the reference matches exact arithmetic to ~1e-12; the script asserts this against a direct
implementation so a silent change in scikit-learn shows up here.

The "ties" cases (integer lattices, duplicated points, an evenly spaced line) have many equal distances;
they check that the Rust code breaks ties exactly as scipy's algorithms do (nn_chain for
average/complete/weighted/ward, the MST for single, the heap-based generic algorithm for
centroid/median), because every distance and update there is computed exactly.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import scipy
import sklearn
from scipy.cluster.hierarchy import ClusterWarning, fcluster, linkage
from sklearn.cluster import AgglomerativeClustering
from sklearn.metrics import calinski_harabasz_score, davies_bouldin_score

SEED = 20240917
METHODS = ["average", "centroid", "complete", "median", "single", "ward", "weighted"]
SKLEARN_LINKAGES = ["ward", "complete", "average", "single"]
ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "perception" / "tests" / "fixtures" / "ahc_reference.json"

# A square point set can look like a distance matrix to scipy; it is not one.
warnings.simplefilter("ignore", ClusterWarning)


def snap(a: np.ndarray, step: float) -> np.ndarray:
    return np.round(a / step) * step


def uniform2d(rng: np.random.Generator, n: int) -> np.ndarray:
    return snap(rng.uniform(0.0, 10.0, size=(n, 2)), 2.0**-16)


def crowd2d(rng: np.random.Generator, n: int) -> np.ndarray:
    """People in a room (metres): groups of 1-5 standing on a small circle around an o-space centre."""
    pts = []
    while len(pts) < n:
        size = int(rng.choice([1, 1, 2, 2, 3, 3, 4, 5]))
        centre = rng.uniform([0.0, 0.0], [14.0, 9.0])
        radius = rng.uniform(0.35, 0.8)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        for m in range(size):
            a = phase + 2.0 * np.pi * m / size + rng.normal(0.0, 0.2)
            r = 0.0 if size == 1 else radius
            pts.append(centre + r * np.array([np.cos(a), np.sin(a)]) + rng.normal(0.0, 0.06, 2))
    return snap(np.array(pts[:n]), 2.0**-16)


def boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    """Bounding boxes of people seen by a 640x480 camera: [x, y, w, h, cx, cy, depth]."""
    rows = []
    while len(rows) < n:
        size = int(rng.choice([1, 2, 2, 3, 4]))
        depth = rng.uniform(1.2, 7.5)
        cx0 = rng.uniform(40.0, 600.0)
        for _ in range(size):
            d = depth + rng.normal(0.0, 0.25)
            h = np.clip(900.0 / d + rng.normal(0.0, 6.0), 60.0, 470.0)
            w = h * rng.uniform(0.3, 0.45)
            cx = cx0 + rng.normal(0.0, 25.0 + 120.0 / d)
            cy = 240.0 + rng.normal(0.0, 8.0)
            x = np.round(cx - w / 2.0)
            y = np.round(cy - h / 2.0)
            w = np.round(w)
            h = np.round(h)
            rows.append([x, y, w, h, x + w / 2.0, y + h / 2.0, snap(np.array(d), 2.0**-10)])
    return np.array(rows[:n])


def box4d(rng: np.random.Generator, n: int) -> np.ndarray:
    return boxes(rng, n)[:, :4]  # feature set A


def box7d(rng: np.random.Generator, n: int) -> np.ndarray:
    return boxes(rng, n)  # feature set C with depth


def tie_cases() -> list[tuple[str, np.ndarray]]:
    grid3 = np.array([[i, j] for i in range(3) for j in range(3)], dtype=float)
    grid4 = np.array([[i, j] for j in range(4) for i in range(4)], dtype=float)
    line = np.array([[2.0 * i, 1.0] for i in range(8)], dtype=float)
    dups = np.array([[0, 0], [3, 4], [0, 0], [3, 4], [3, 4], [9, 9], [0, 0], [10, 9]], dtype=float)
    same = np.array([[1.5, -2.0]] * 5, dtype=float)
    return [("ties_grid3x3", grid3), ("ties_grid4x4", grid4), ("ties_line8", line), ("ties_dups8", dups),
            ("ties_identical5", same)]


def first_merges_labels(Z: np.ndarray, n: int, k: int) -> list[int]:
    """Flat labels after applying the first n-k rows of Z (sklearn's and our K-cut)."""
    parent = list(range(2 * n - 1))

    def find(x: int) -> int:
        while parent[x] != x:
            x = parent[x]
        return x

    for i in range(n - k):
        a, b = int(Z[i, 0]), int(Z[i, 1])
        parent[find(a)] = n + i
        parent[find(b)] = n + i
    return canonical([find(p) for p in range(n)])


def canonical(labels) -> list[int]:
    seen: dict[int, int] = {}
    return [seen.setdefault(int(l), len(seen)) for l in labels]


def exact_db(X: np.ndarray, labels: list[int]) -> float:
    """davies_bouldin_score with direct (not expanded) Euclidean distances."""
    lab = np.asarray(labels)
    ks = sorted(set(labels))
    cents = np.array([X[lab == k].mean(axis=0) for k in ks])
    intra = np.array([np.mean(np.sqrt(((X[lab == k] - c) ** 2).sum(axis=1))) for k, c in zip(ks, cents)])
    cd = np.sqrt(((cents[:, None, :] - cents[None, :, :]) ** 2).sum(axis=2))
    if np.allclose(intra, 0) or np.allclose(cd, 0):
        return 0.0
    cd[cd == 0] = np.inf
    return float(np.mean(np.max((intra[:, None] + intra) / cd, axis=1)))


def thresholds(Z: np.ndarray) -> list[float]:
    h = np.unique(Z[:, 2])
    if len(h) == 1:
        return [float(h[0]) * 0.5, float(h[0]) * 1.5 + 0.25]
    out = []
    for q in (len(h) // 3, (2 * len(h)) // 3):
        q = min(max(q, 0), len(h) - 2)
        out.append(float(0.5 * (h[q] + h[q + 1])))
    return sorted(set(out))


def best(scores: list[dict], key: str, highest: bool) -> tuple[int | None, float | None]:
    """Selected K (ties to the smaller K) and the relative gap to the runner-up."""
    if not scores:
        return None, None
    vals = [(s[key], s["k"]) for s in scores]
    sign = -1.0 if highest else 1.0
    ranked = sorted(vals, key=lambda v: (sign * v[0], v[1]))
    k = ranked[0][1]
    if len(ranked) == 1:
        return k, None
    a, b = ranked[0][0], ranked[1][0]
    gap = abs(a - b) / max(abs(a), abs(b), 1e-300)
    return k, gap


def case(name: str, X: np.ndarray) -> dict:
    n = len(X)
    out: dict = {"name": name, "points": X.tolist(), "ties": name.startswith("ties"), "linkage": {},
                 "fcluster": [], "sklearn": [], "scores": []}
    if n < 2:
        for m in METHODS:
            out["linkage"][m] = []
        out["best_k_ch"] = out["best_k_db"] = None
        out["gap_ch"] = out["gap_db"] = None
        return out
    Zs = {}
    for m in METHODS:
        Z = linkage(X, method=m)
        Zs[m] = Z
        out["linkage"][m] = [[int(r[0]), int(r[1]), float(r[2]), int(r[3])] for r in Z]
        for t in thresholds(Z):
            out["fcluster"].append({"method": m, "t": t,
                                    "labels": canonical(fcluster(Z, t, criterion="distance"))})
    for lk in SKLEARN_LINKAGES:
        for k in sorted({1, 2, n // 3, n // 2, n - 1, n} & set(range(1, n + 1))):
            labels = canonical(AgglomerativeClustering(n_clusters=k, linkage=lk).fit(X).labels_)
            mine = first_merges_labels(Zs[lk], n, k)
            # sklearn's single linkage uses its own MST, so it may break ties differently from scipy.
            out["sklearn"].append({"linkage": lk, "k": k, "labels": labels, "same_as_scipy": labels == mine})
            if labels != mine and not out["ties"]:
                sys.exit(f"{name}: sklearn {lk} K={k} disagrees with the scipy tree cut")
    Z = Zs["average"]
    for k in range(2, n):
        labels = first_merges_labels(Z, n, k)
        ch = float(calinski_harabasz_score(X, labels))
        db = float(davies_bouldin_score(X, labels))
        ex = exact_db(X, labels)
        if abs(db - ex) > 1e-11 * max(abs(ex), 1.0):
            sys.exit(f"{name}: K={k} sklearn DB {db!r} vs exact {ex!r}: grid snapping no longer suffices")
        out["scores"].append({"k": k, "labels": labels, "ch": ch, "db": db})
    out["best_k_ch"], out["gap_ch"] = best(out["scores"], "ch", highest=True)
    out["best_k_db"], out["gap_db"] = best(out["scores"], "db", highest=False)
    return out


def main() -> None:
    rng = np.random.default_rng(SEED)
    cases = []
    for kind, gen, sizes in [
        ("uniform2d", uniform2d, [1, 2, 3, 6, 18, 64]),
        ("crowd2d", crowd2d, [1, 2, 3, 6, 18, 40, 64]),
        ("box4d", box4d, [2, 3, 6, 18, 64]),
        ("box7d", box7d, [1, 3, 6, 18, 64]),
    ]:
        for n in sizes:
            cases.append(case(f"{kind}_n{n}", gen(rng, n)))
    for name, X in tie_cases():
        cases.append(case(name, X))
    doc = {
        "generator": "tools/python/ahc_reference.py",
        "seed": SEED,
        "versions": {"numpy": np.__version__, "scipy": scipy.__version__, "sklearn": sklearn.__version__},
        "cases": cases,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    # One case per line keeps diffs of a regenerated fixture readable.
    body = ",\n".join(json.dumps(c, separators=(",", ":")) for c in cases)
    head = json.dumps({k: v for k, v in doc.items() if k != "cases"}, separators=(",", ":"))[:-1]
    OUT.write_text(head + ',"cases":[\n' + body + "\n]}\n")
    json.loads(OUT.read_text())  # the file we wrote parses
    n_single_differs = sum(not s["same_as_scipy"] for c in cases for s in c["sklearn"])
    print(f"wrote {OUT.relative_to(ROOT)}: {len(cases)} cases, {OUT.stat().st_size} bytes, "
          f"{n_single_differs} sklearn cuts break ties differently from scipy")


if __name__ == "__main__":
    main()
