"""The main job's command line: ``ptool demo`` / ``assess`` / ``evaluate`` (project.cli), in-process."""

from __future__ import annotations

import json

import numpy as np

from conftest import run_cli as _run

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_demo_assesses_the_built_in_hammer(tmp_path):
    """The README's main job (fewer seeds): a category, regions on the cloud, a rigid pose, files."""
    js, png = tmp_path / "demo.json", tmp_path / "demo.png"
    rc, out, err = _run(["demo", "--task", "hammering_nail", "--seeds", "3", "--json", js, "--png", png])
    assert rc == 0, err
    (r,) = json.loads(js.read_text())["results"]
    assert r["task"] == "hammering_nail" and r["category"] in (1, 2, 3, 4) and f"category {r['category']}" in out
    assert r["grasp_indices"] and r["action_indices"]
    if not r["single_part"]:  # two parts: each cloud point belongs to at most one
        assert not set(r["grasp_indices"]) & set(r["action_indices"])
    T = np.asarray(r["pose_cloud_to_task"])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert len(r["ptool"]) == 25 and r["mass_kg"] > 0
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_evaluate_passes_the_partial_view_preset(tmp_path, monkeypatch):
    """``--partial-view`` reaches projection as ``fit_config=PARTIAL_VIEW``; without it the
    default settings (and so the cached results' keys) are unchanged."""
    import project
    import ptool_jax as pt

    seen = []

    def spy(*args, **kw):
        seen.append(kw)
        (tmp_path / "report.md").write_text("report")
        return {}

    monkeypatch.setattr(project, "evaluate", spy)
    for flag in ([], ["--partial-view"]):
        rc, _, err = _run(["evaluate", tmp_path, "--out", tmp_path, *flag])
        assert rc == 0, err
    assert "fit_config" not in seen[0] and seen[1]["fit_config"] == pt.PARTIAL_VIEW
