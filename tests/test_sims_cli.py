"""``ptool simulate``: the CSV it writes, its picture, and its errors (hammering: fast)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_one_line_error, run_cli

from sims_mjx import EXAMPLE_TOOLS, simulate

TOOLS = ("hammer", "chopstick", "plastic_spatula")


@pytest.fixture(scope="module")
def vectors() -> np.ndarray:
    return np.stack([EXAMPLE_TOOLS[n] for n in TOOLS])


def _read_csv(path) -> tuple[list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])


@pytest.mark.parametrize("ext", [".csv", ".npy"])
def test_simulate_writes_one_row_per_ptool_in_input_order(vectors, tmp_path, ext):
    src = tmp_path / f"tools{ext}"
    if ext == ".npy":
        np.save(src, vectors)
    else:
        np.savetxt(src, vectors, delimiter=",")
    out = tmp_path / "out.csv"
    rc, stdout, _ = run_cli(["simulate", "--task", "hammering_nail", "--ptools", src, "--runs", "2", "--out", out])
    assert rc == 0
    header, rows = _read_csv(out)
    assert header == ["index", "output", "run_1", "run_2", "failed", "category"]
    ref = simulate(vectors, "hammering_nail", runs=2, seed=0)
    assert rows[:, 0].tolist() == [0, 1, 2]
    np.testing.assert_allclose(rows[:, 1], ref.output, rtol=1e-8)
    np.testing.assert_allclose(rows[:, 2:4], ref.runs, rtol=1e-8)
    assert rows[:, 4].tolist() == ref.failed.astype(int).tolist()
    assert rows[:, 5].tolist() == ref.category.tolist()
    assert rows[0, 1] > rows[1, 1] and rows[0, 1] > rows[2, 1]  # the hammer drives the nail deepest
    assert "3 p-tools, 2 runs each" in stdout and "categories:" in stdout


def test_simulate_png_draws_the_rollout(vectors, tmp_path):
    src, png = tmp_path / "tools.npy", tmp_path / "roll.png"
    np.save(src, vectors[:1])
    rc, _, _ = run_cli(["simulate", "--task", "hammering_nail", "--ptools", src, "--runs", "1", "--png", png])
    assert rc == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


@pytest.mark.parametrize(
    "case, text",
    [
        ("txt", "--ptools must be .npy or .csv"),
        ("columns", "one 25-number p-tool per row"),
        ("missing", "no such file"),
        ("garbled", "cannot read"),
        ("runs", "--runs"),
        ("mass", "--mass goes with --mesh"),
        ("mesh_mass", "--mesh needs --mass"),
        ("nan", "finite"),
    ],
)
def test_simulate_bad_input_is_one_error_line(vectors, tmp_path, case, text):
    src = tmp_path / "tools.csv"
    np.savetxt(src, vectors, delimiter=",")
    args = ["--ptools", src]
    if case == "txt":
        args = ["--ptools", tmp_path / "tools.txt"]
        np.savetxt(args[1], vectors)
    elif case == "columns":
        np.savetxt(src, vectors[:, :24], delimiter=",")
    elif case == "missing":
        args = ["--ptools", tmp_path / "none.csv"]
    elif case == "garbled":
        src.write_text("1,2,x\n")
    elif case == "runs":
        args += ["--runs", "0"]
    elif case == "mass":
        args += ["--mass", "0.3"]
    elif case == "mesh_mass":
        args = ["--mesh", tmp_path / "tool.ply"]
    elif case == "nan":
        bad = vectors.copy()
        bad[1, 3] = np.nan
        np.savetxt(src, bad, delimiter=",")
    rc, stdout, err = run_cli(["simulate", "--task", "hammering_nail", *args])
    assert_one_line_error(rc, err, text)
    assert stdout == ""
