"""``edgedeform bench --build`` (issue 20): the graph build's workers and report, on a mesh just
over the exact-order limit."""

from __future__ import annotations

import numpy as np


def test_build_worker_measures_the_three_variants(tmp_path):
    from edgedeform.app.studies.bench import _build_report, build_worker, bumpy_torus, verdicts
    from edgedeform.core.collapse.greedy import EXACT_VERTICES

    vertices, faces = bumpy_torus(60_000)
    assert len(vertices) > EXACT_VERTICES  # the collapse takes the rounds here
    path = tmp_path / "torus.npz"
    np.savez(path, vertices=vertices, faces=faces)
    rows = [build_worker(str(path), variant) for variant in ("farthest", "collapse", "exact")]
    for row in rows:
        row["mesh"] = "torus"
        assert row["vertices"] == 60_000 and row["nodes"] == 200
        assert row["nodes_cpu_s"] > 0 and row["peak_rss_mib"] >= row["baseline_rss_mib"] > 0
    farthest, collapse, exact = rows
    # A closed torus's simplified mesh: E = 3 V (Euler characteristic 0).
    assert collapse["edges"] == exact["edges"] == 600
    # The rounds keep the graph's edges as short, relative to the node spacing, as the exact
    # order's (what the issue measured as long, irregular edges).
    assert collapse["edge_over_spacing_p95"] <= 1.2 * exact["edge_over_spacing_p95"]
    report = "\n".join(_build_report(rows))
    assert "exact" in report and "farthest" in report
    names = [v["target"] for v in verdicts({"build": rows})]
    assert "collapse build / farthest build, torus, CPU (x)" in names
    assert "collapse build / before (exact order), torus, CPU (x)" in names
