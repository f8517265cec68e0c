"""The main job's command line: ``ptool demo`` / ``assess`` / ``evaluate`` (project.cli), in-process."""

from __future__ import annotations

import json

import numpy as np
import pytest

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


@pytest.fixture
def evaluate_calls(tmp_path, monkeypatch):
    """The keyword arguments of each ``project.evaluate`` call ``ptool evaluate`` makes (a spy
    that writes the report the command prints)."""
    import project

    seen = []

    def spy(*args, **kw):
        seen.append(kw)
        (tmp_path / "report.md").write_text("report")
        return {}

    monkeypatch.setattr(project, "evaluate", spy)
    return seen


def test_evaluate_passes_the_partial_view_preset(tmp_path, evaluate_calls):
    """``--partial-view`` reaches projection as ``fit_config=PARTIAL_VIEW``; without it the
    default settings (and so the cached results' keys) are unchanged."""
    import ptool_jax as pt

    for flag in ([], ["--partial-view"]):
        rc, _, err = _run(["evaluate", tmp_path, "--out", tmp_path, *flag])
        assert rc == 0, err
    assert "fit_config" not in evaluate_calls[0] and evaluate_calls[1]["fit_config"] == pt.PARTIAL_VIEW


def test_steps_reach_the_gradient_refinement_only_in_gradient_mode(tmp_path, evaluate_calls):
    """``--steps N`` reaches projection as ``gradient=GradientConfig(steps=N)`` with ``--mode
    gradient``; in random mode nothing is passed (cached results' keys unchanged); 0 is refused."""
    import project

    for flags in (["--steps", "5"], ["--mode", "gradient", "--steps", "5"], ["--mode", "gradient"]):
        rc, _, err = _run(["evaluate", tmp_path, "--out", tmp_path, *flags])
        assert rc == 0, err
    default, five, gradient = evaluate_calls
    assert "gradient" not in default
    assert five["gradient"] == project.GradientConfig(steps=5) and gradient["gradient"] == project.GradientConfig()
    rc, _, err = _run(["evaluate", tmp_path, "--mode", "gradient", "--steps", "0"])
    assert rc != 0 and "--steps" in err and "at least 1" in err
