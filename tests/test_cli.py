"""Tests for the ``ptool`` command line (ptool_jax.cli), run in-process through ``main``.

The first fit JIT-compiles the fitter (10-20 s on a CPU); the fits below all use the
same compiled program (the CLI fits one cloud per call), so each later one costs well
under a second. The built-in example runs once for the whole module.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ptool_jax import SUBFITS, find_data_dir
from ptool_jax.cli import EXAMPLE_PARTS, example_tool_cloud, main

from conftest import assert_one_line_error as _assert_one_line_error
from conftest import run_cli as _run

FIT_KEYS = {"file", "segment", "kind", "sq_kind", "scale", "shape", "euler_zyz", "centre", "taper", "bend",
            "fit_score", "n_points"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DATA = find_data_dir()
HAMMER = DATA / "toolweb" / "meshes" / "hammer_1_3dwh.ply" if DATA is not None else None
# two segments: extract_ptools then fits with the same compiled program as the CLI's fits
# (on >= 2 cores), which keeps this module fast; its label masses also differ between
# the label files (0.0502 kg in lifting_pancake.csv, the reference's, 0.0538 kg in
# hammering_nail.csv), which checks that the lookup prefers the right file
SPOON = DATA / "toolweb" / "meshes" / "spoon_12_3dwh.ply" if DATA is not None else None


def _write_ply(path: Path, points: np.ndarray) -> Path:
    """ASCII PLY with x y z only (``nan`` rows written as such)."""
    lines = ["ply", "format ascii 1.0", f"element vertex {len(points)}", "property float x",
             "property float y", "property float z", "end_header"]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in points]
    path.write_text("\n".join(lines) + "\n")
    return path


def _ellipsoid(n: int = 2000, half=(0.02, 0.03, 0.06), seed: int = 0) -> np.ndarray:
    """Points on an ellipsoid surface (m): a superellipsoid with shape (1, 1)."""
    d = np.random.default_rng(seed).normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * np.asarray(half)


# ----------------------------------------------------------------------------- fit --example


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("example")
    js, png = d / "fits.json", d / "fits.png"
    rc, out, err = _run(["fit", "--example", "--json", js, "--png", png])
    return rc, out, err, js, png


def test_fit_example(example_run):
    rc, out, err, js, png = example_run
    assert rc == 0, err
    fits = json.loads(js.read_text())
    assert len(fits) == 2
    for fit, (name, part) in zip(fits, EXAMPLE_PARTS.items()):
        assert set(fit) == FIT_KEYS
        assert fit["kind"] in SUBFITS
        assert fit["sq_kind"] in ("superellipsoid", "superparaboloid")
        assert isinstance(fit["segment"], int)
        assert len(fit["scale"]) == 3 and len(fit["shape"]) == 2 and len(fit["euler_zyz"]) == 3
        assert len(fit["centre"]) == 3 and len(fit["taper"]) == 2
        assert isinstance(fit["n_points"], int) and 20 <= fit["n_points"] <= 1500
        assert all(v > 0 for v in fit["scale"])
        true_max = max(part["scale"])
        assert abs(max(fit["scale"]) - true_max) <= 0.25 * true_max, (name, fit["scale"])
        # The score D(P,S) + D(S,P) of even an exact fit is the sample spacing: about
        # 4.2 mm (handle) and 3.3 mm (head) with 1000 points. A wrong local minimum of the
        # handle scores about 6 mm; 5 mm separates the two.
        assert 0 < fit["fit_score"] < 5e-3, (name, fit["fit_score"])
    assert [f["segment"] for f in fits] == [0, 1]
    # the head is centred 130 mm up the handle
    assert fits[1]["centre"][2] == pytest.approx(0.13, abs=0.01)
    data = png.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 10_000
    # the table and the summary line
    assert "fit score (mm)" in out and "scale (mm)" in out
    assert "example hammer: handle fitted as" in out
    assert "Traceback" not in err


def test_example_cloud():
    pts, seg = example_tool_cloud(0)
    assert pts.shape == (3000, 3) and seg.shape == (3000,)
    assert set(np.unique(seg)) == {0, 1}
    handle, head = pts[seg == 0], pts[seg == 1]
    assert np.ptp(handle[:, 2]) == pytest.approx(0.24, abs=0.005)  # 2 x 120 mm along z
    assert np.ptp(head[:, 0]) == pytest.approx(0.10, abs=0.003)  # the head's 50 mm half-size along x


# ----------------------------------------------------------------------------- fit files


def test_fit_ply(tmp_path):
    path = _write_ply(tmp_path / "ellipsoid.ply", _ellipsoid())
    js = tmp_path / "out.json"
    rc, out, err = _run(["fit", path, "--json", js])
    assert rc == 0, err
    fits = json.loads(js.read_text())
    assert len(fits) == 1
    (fit,) = fits
    assert set(fit) == FIT_KEYS
    assert fit["segment"] is None
    assert fit["file"] == str(path)
    assert max(fit["scale"]) == pytest.approx(0.06, rel=0.25)
    assert "ellipsoid.ply" in out


def test_fit_partial_view_flag_selects_the_preset(tmp_path, monkeypatch):
    """``--partial-view`` fits with ``PARTIAL_VIEW``, ``--any-view`` with ``ANY_VIEW`` (their
    accuracy is tested in test_fit), and the two exclude each other.

    The spy records the configuration and fits with the defaults, whose program this
    module's other tests have compiled: compiling ``PARTIAL_VIEW`` here as well cost
    80 s of a worker while test_fit compiled it on the other."""
    import ptool_jax._fit as fit_module
    from ptool_jax import ANY_VIEW, PARTIAL_VIEW, FitConfig

    seen = []
    real = fit_module.fit_superquadrics

    def spy(clouds, key, config, **kw):
        seen.append(config)
        return real(clouds, key, FitConfig(), **kw)

    monkeypatch.setattr(fit_module, "fit_superquadrics", spy)
    path = _write_ply(tmp_path / "e.ply", _ellipsoid())
    js = {}
    for flag in ([], ["--partial-view"], ["--any-view"]):
        js[tuple(flag)] = tmp_path / f"fit{len(js)}.json"
        rc, out, err = _run(["fit", path, *flag, "--json", js[tuple(flag)]])
        assert rc == 0, err
    assert seen == [FitConfig(), PARTIAL_VIEW, ANY_VIEW]
    # --any-view says which fits were refitted (the spy's defaults refit none)
    assert "0 of 1 refitted" in out
    (fit,) = json.loads(js[("--any-view",)].read_text())
    assert fit["refitted"] is False and "refitted" not in json.loads(js[()].read_text())[0]
    rc, _, err = _run(["fit", path, "--partial-view", "--any-view"])
    assert rc != 0 and "not allowed with" in err


def test_units_mm(tmp_path):
    path = _write_ply(tmp_path / "scan_mm.ply", _ellipsoid() * 1e3)  # 120 mm long, written in mm
    js = tmp_path / "mm.json"
    rc, _, err = _run(["fit", path, "--units", "mm", "--json", js])
    assert rc == 0, err
    assert "warning" not in err
    (fit,) = json.loads(js.read_text())
    assert max(fit["scale"]) == pytest.approx(0.06, rel=0.25)  # metres
    assert fit["fit_score"] < 0.01
    # without --units the size gives a one-line warning that suggests --units mm
    rc, _, err = _run(["fit", path])
    assert rc == 0
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and warn[0].startswith("ptool: warning: ") and "--units mm" in warn[0]
    assert "UnitsWarning" not in err


def _bad_file(kind: str, d: Path) -> Path:
    if kind == "missing":
        return d / "no_such_cloud.ply"
    if kind == "empty_ply":
        return _write_ply(d / "empty_cloud.ply", np.zeros((0, 3)))
    if kind == "empty_xyz":
        p = d / "empty_cloud.xyz"
        p.write_text("")
        return p
    if kind == "nan":
        pts = _ellipsoid(200)
        pts[17, 1] = np.nan
        return _write_ply(d / "nan_cloud.ply", pts)
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["missing", "empty_ply", "empty_xyz", "nan"])
def test_fit_bad_input(kind, tmp_path, capsys):
    path = _bad_file(kind, tmp_path)
    rc = main(["fit", str(path)])
    cap = capsys.readouterr()
    _assert_one_line_error(rc, cap.err, path.name)
    assert cap.out == ""


@pytest.mark.parametrize(
    "argv, text",
    [
        (["fit"], "no CLOUD"),
        (["fit", "--example", "--units", "cm"], "--units"),
        (["fit", "--example", "--seed", "x"], "--seed"),
        (["fit", "--example", "--json", "/no/such/folder/out.json"], "/no/such/folder"),
        (["frobnicate"], "frobnicate"),
        (["extract", "--mass", "-1", "x.ply"], "--mass"),
    ],
)
def test_bad_arguments(argv, text, capsys):
    rc = main(argv)
    _assert_one_line_error(rc, capsys.readouterr().err, text)


def test_help(capsys):
    assert main(["fit", "--help"]) == 0
    out = capsys.readouterr().out
    assert "ptool fit --example" in out and "--per-segment" in out
    assert main(["extract", "--help"]) == 0
    assert "ptool extract" in capsys.readouterr().out


@pytest.mark.skipif(HAMMER is None or not HAMMER.is_file(), reason="shared data not available")
def test_fit_per_segment_toolweb(tmp_path):
    js = tmp_path / "hammer.json"
    rc, out, err = _run(["fit", "--per-segment", HAMMER, "--json", js])
    assert rc == 0, err
    fits = json.loads(js.read_text())
    assert len(fits) >= 2
    segs = [f["segment"] for f in fits]
    assert all(isinstance(s, int) for s in segs) and len(set(segs)) == len(segs)
    for f in fits:
        assert set(f) == FIT_KEYS and f["kind"] in SUBFITS
        assert all(0 < v < 0.5 for v in f["scale"])
    assert "hammer_1_3dwh.ply" in out


# ----------------------------------------------------------------------------- extract


def _extract_available() -> bool:
    try:
        from ptool_jax._ptool import extract_ptools  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def extract_run(tmp_path_factory):
    if not _extract_available():
        pytest.skip("ptool extraction not available")
    if SPOON is None or not SPOON.is_file():
        pytest.skip("shared data not available")
    js = tmp_path_factory.mktemp("extract") / "ptools.json"
    rc, out, err = _run(["extract", SPOON, "--json", js])  # mass from the label files
    return rc, out, err, js


def test_extract(extract_run):
    rc, out, err, js = extract_run
    assert rc == 0, err
    res = json.loads(js.read_text())
    assert set(res) == {"file", "mass_kg", "segments", "ptools"}
    assert res["file"] == str(SPOON)
    assert res["mass_kg"] == pytest.approx(0.0502)
    assert len(res["segments"]) >= 2 and all(isinstance(s, int) for s in res["segments"])
    assert len(res["ptools"]) >= 1
    for p in res["ptools"]:
        assert set(p) == {"vector", "grasp_segment", "action_segment", "orientation", "fit_score"}
        assert len(p["vector"]) == 25 and all(math.isfinite(v) for v in p["vector"])
        assert p["grasp_segment"] in res["segments"] and p["action_segment"] in res["segments"]
        assert 0 <= p["orientation"] <= 5
        assert p["fit_score"] >= 0
        assert p["vector"][24] == pytest.approx(res["mass_kg"])
    assert "p-tools" in out and "lifting_pancake.csv" in out


def test_extract_needs_mass(tmp_path, capsys):
    """A mesh that is in no label file, without --mass: a clear error asking for --mass."""
    path = _write_ply(tmp_path / "unknown_tool.ply", _ellipsoid(200))
    rc = main(["extract", str(path)])
    _assert_one_line_error(rc, capsys.readouterr().err, "unknown_tool.ply", "--mass")


def test_extract_missing_file(tmp_path, capsys):
    rc = main(["extract", str(tmp_path / "nope.ply"), "--mass", "0.3"])
    _assert_one_line_error(rc, capsys.readouterr().err, "nope.ply")
