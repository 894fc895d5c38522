"""The exported C evaluator, compiled with the system compiler, against the Python evaluator."""

from __future__ import annotations

import math
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from services.explicit._settings import C_FLOAT_MEMBERSHIP_TOL, MEMBERSHIP_TOL
from services.explicit.codegen import export_c
from services.explicit.tree import SearchTree
from tests.explicit.test_tree import (
    N_POINTS,
    Partition,
    box_grid,
    box_points_clear_of_F,
    feasible_tree,
    interior_points,
    point_evaluator,
    saturated_1d,
    saturated_2d,
    solved_partition,
    voronoi,
)

CC = shutil.which("gcc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]
#: Seconds the compiler or the driver may take before the test fails.
RUN_TIMEOUT = 120
#: Points for the single-precision export are kept this far (scaled units) from every tree hyperplane
#: and from the boundary of F, beyond float rounding, so that both evaluators take the same branch.
FLOAT_MARGIN = 1e-4

pytestmark = pytest.mark.skipif(CC is None, reason="no system C compiler (gcc)")

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "NAME.h"

/* Reads whitespace-separated theta vectors (hex or decimal floats) from stdin; prints per vector the
 * return code and the outputs as exact hex floats. */
int main(void)
{
    char word[64];
    NAME_float theta[NAME_N_THETA], out[NAME_N_OUT];
    int i, rc;
    for (;;) {
        for (i = 0; i < NAME_N_THETA; ++i) {
            if (scanf("%63s", word) != 1) {
                return 0;
            }
            theta[i] = (NAME_float) strtod(word, NULL);
        }
        for (i = 0; i < NAME_N_OUT; ++i) {
            out[i] = 0;
        }
        rc = NAME_evaluate(theta, out);
        printf("%d", rc);
        for (i = 0; i < NAME_N_OUT; ++i) {
            printf(" %a", (double) out[i]);
        }
        printf("\n");
    }
}
"""


def compile_law(folder: pathlib.Path, partition: Partition, tree: SearchTree, float_type: str,
                name: str = "law") -> pathlib.Path:
    h_path, c_path = export_c(folder, name, tree, partition.laws_K, partition.laws_k, partition.A_F,
                              partition.b_F, float_type=float_type)
    driver = folder / "driver.c"
    driver.write_text(DRIVER.replace("NAME_N_", name.upper() + "_N_").replace("NAME", name))
    binary = folder / "driver"
    subprocess.run([CC, *CFLAGS, "-I", str(folder), str(c_path), str(driver), "-o", str(binary)],
                   check=True, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    return binary


def run_law(binary: pathlib.Path, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return codes (k,) and outputs (k, n_out) of the compiled evaluator at each row of ``points``."""
    text = "\n".join(" ".join(float(x).hex() for x in row) for row in points) + "\n"
    result = subprocess.run([str(binary)], input=text, check=True, capture_output=True, text=True,
                            timeout=RUN_TIMEOUT)
    lines = result.stdout.splitlines()
    assert len(lines) == points.shape[0]
    codes = np.array([int(line.split()[0]) for line in lines])
    values = np.array([[float.fromhex(v) for v in line.split()[1:]] for line in lines])
    return codes, values


def outside_points(partition: Partition, n: int, seed: int) -> np.ndarray:
    """Points of the box enlarged by 20 % that lie outside the box by at least 1e-6 of its width."""
    rng = np.random.default_rng(seed)
    width = partition.hi - partition.lo
    points = rng.uniform(partition.lo - 0.2 * width, partition.hi + 0.2 * width, (4 * n, width.size))
    excess = np.maximum(partition.lo - points, points - partition.hi) / width
    return points[excess.max(axis=1) > 1e-6][:n]


CASES = {
    "saturated-1d": saturated_1d,
    "saturated-2d": saturated_2d,
    "grid-3d-shared": lambda: box_grid((4, 3, 5), 7, seed=2, n_out=2),
    "voronoi-2d": lambda: voronoi(40, 2, seed=3),
    "voronoi-4d": lambda: voronoi(12, 4, seed=7, n_out=3),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request) -> tuple[Partition, SearchTree]:
    partition = CASES[request.param]()
    return partition, partition.tree()


def test_double_export_agrees_with_python(case, tmp_path) -> None:
    partition, tree = case
    binary = compile_law(tmp_path, partition, tree, "double")
    inside, laws = interior_points(partition, N_POINTS, seed=21)
    outside = outside_points(partition, 500, seed=22)
    codes, values = run_law(binary, np.vstack([inside, outside]))
    assert np.all(codes[: len(inside)] == 0)
    assert np.all(codes[len(inside):] != 0)
    evaluate = point_evaluator(tree, partition.laws_K, partition.laws_k, partition.A_F,
                               partition.b_F + MEMBERSHIP_TOL)
    expected = np.array([evaluate(p) for p in inside.tolist()])
    np.testing.assert_allclose(values[: len(inside)], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(expected, partition.reference(inside, laws), rtol=1e-12, atol=1e-12)
    assert all(evaluate(p) is None for p in outside.tolist())


def test_float_export_agrees_with_python(case, tmp_path) -> None:
    partition, tree = case
    binary = compile_law(tmp_path, partition, tree, "float")
    inside, laws = interior_points(partition, N_POINTS, seed=23)
    half = 0.5 * (partition.hi - partition.lo)
    # Distance of every point to every node hyperplane, in scaled units.
    scale = np.linalg.norm(tree.normal * half, axis=1)
    clear = np.all(np.abs(inside @ tree.normal.T - tree.offset) > FLOAT_MARGIN * scale, axis=1)
    clear &= np.all(np.abs(inside - partition.lo) > FLOAT_MARGIN * half, axis=1)
    clear &= np.all(np.abs(partition.hi - inside) > FLOAT_MARGIN * half, axis=1)
    assert clear.sum() > N_POINTS // 2
    inside, laws = inside[clear], laws[clear]
    codes, values = run_law(binary, inside)
    assert np.all(codes == 0)
    expected = partition.reference(inside, laws)
    # Single precision: relative error of a dot product of a few terms of size up to max |K||θ|.
    magnitude = np.abs(partition.laws_K).max() * np.abs(inside).max(axis=1, keepdims=True) + 1.0
    assert np.all(np.abs(values - expected) <= 1e-5 * magnitude * partition.lo.size)
    outside = outside_points(partition, 500, seed=24)
    far = np.max(np.maximum(partition.lo - outside, outside - partition.hi) / half, axis=1)
    codes, _ = run_law(binary, outside[far > 10 * C_FLOAT_MEMBERSHIP_TOL])
    assert np.all(codes != 0)


def test_nan_is_outside(tmp_path) -> None:
    partition = saturated_2d()
    binary = compile_law(tmp_path, partition, partition.tree(), "double")
    codes, _ = run_law(binary, np.array([[math.nan, 0.0], [0.0, math.nan], [0.5, 0.5]]))
    assert codes[0] != 0 and codes[1] != 0 and codes[2] == 0


def test_single_law_exports_without_a_tree(tmp_path) -> None:
    partition = box_grid((2, 2), 1, seed=3)
    tree = partition.tree()
    assert tree.n_nodes == 0
    binary = compile_law(tmp_path, partition, tree, "double")
    points, laws = interior_points(partition, 200, seed=25)
    codes, values = run_law(binary, points)
    assert np.all(codes == 0)
    np.testing.assert_allclose(values, partition.reference(points, laws), rtol=1e-12, atol=1e-12)


def test_export_is_deterministic(tmp_path) -> None:
    partition = voronoi(20, 3, seed=8)
    tree = partition.tree()
    first = export_c(tmp_path / "a", "ctl", tree, partition.laws_K, partition.laws_k, partition.A_F,
                     partition.b_F)
    rebuilt = voronoi(20, 3, seed=8).tree()
    second = export_c(tmp_path / "b", "ctl", rebuilt, partition.laws_K, partition.laws_k,
                      partition.A_F, partition.b_F)
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes()
    text = first[1].read_text()
    assert "malloc" not in text and "static const" in text
    assert "int ctl_evaluate(const ctl_float *theta, ctl_float *out)" in text


def test_bad_inputs_are_refused(tmp_path) -> None:
    partition = saturated_2d()
    tree = partition.tree()
    args = (tree, partition.laws_K, partition.laws_k, partition.A_F, partition.b_F)
    with pytest.raises(ValueError, match="C identifier"):
        export_c(tmp_path, "2law", *args)
    with pytest.raises(ValueError, match="float_type"):
        export_c(tmp_path, "law", *args, float_type="half")
    K = partition.laws_K.copy()
    K[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        export_c(tmp_path, "law", tree, K, partition.laws_k, partition.A_F, partition.b_F)
    with pytest.raises(ValueError, match="beyond"):
        export_c(tmp_path, "law", tree, partition.laws_K[:2], partition.laws_k[:2], partition.A_F,
                 partition.b_F)


def test_export_of_a_solved_mpqp(tmp_path) -> None:
    """On a solved random mp-QP, where F is smaller than the box: the C law equals law.evaluate on
    10 000 points of the box and refuses exactly the points that the Python law refuses."""
    partition, law = solved_partition(1)
    h_path, c_path = law.export_c(tmp_path, name="mpqp")
    assert (h_path.name, c_path.name) == ("mpqp.h", "mpqp.c")
    driver = tmp_path / "driver.c"
    driver.write_text(DRIVER.replace("NAME_N_", "MPQP_N_").replace("NAME", "mpqp"))
    binary = tmp_path / "driver"
    subprocess.run([CC, *CFLAGS, "-I", str(tmp_path), str(c_path), str(driver), "-o", str(binary)],
                   check=True, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    rng = np.random.default_rng(26)
    points = rng.uniform(partition.lo, partition.hi, (N_POINTS, partition.lo.size))
    # Keep clear of F's boundary so that the last bit of a dot product cannot decide inside/outside.
    slack = points @ law.A_F.T - law.b_F
    points = points[np.all(np.abs(slack) > 1e-7, axis=1)]
    expected = law.evaluate(points)
    codes, values = run_law(binary, points)
    inside = ~np.isnan(expected[:, 0])
    assert 0 < inside.sum() < len(points)
    np.testing.assert_array_equal(codes == 0, inside)
    np.testing.assert_allclose(values[inside], expected[inside], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("float_type", ["double", "float"])
def test_export_of_a_tree_that_tests_the_feasible_set(tmp_path, float_type: str) -> None:
    partition, law = solved_partition(1)
    tree = feasible_tree(partition, law)
    h_path, c_path = export_c(tmp_path, "law", tree, law.laws_K, law.laws_k, law.A_F, law.b_F,
                              float_type=float_type)
    assert "A_F" not in c_path.read_text()
    driver = tmp_path / "driver.c"
    driver.write_text(DRIVER.replace("NAME_N_", "LAW_N_").replace("NAME", "law"))
    binary = tmp_path / "driver"
    subprocess.run([CC, *CFLAGS, "-I", str(tmp_path), str(c_path), str(driver), "-o", str(binary)],
                   check=True, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    points, outside = box_points_clear_of_F(partition, law, N_POINTS, seed=27)
    if float_type == "float":
        # Away from F's boundary and the tree's planes by more than float rounding (scaled units).
        half = 0.5 * (partition.hi - partition.lo)
        slack = np.abs(points @ law.A_F.T - law.b_F).min(axis=1)
        scale = np.linalg.norm(tree.normal * half, axis=1)
        clear = (slack > FLOAT_MARGIN) & np.all(
            np.abs(points @ tree.normal.T - tree.offset) > FLOAT_MARGIN * scale, axis=1)
        points, outside = points[clear], outside[clear]
    codes, values = run_law(binary, points)
    np.testing.assert_array_equal(codes != 0, outside)
    expected = law.evaluate(points)
    tol = 1e-12 if float_type == "double" else 1e-4
    np.testing.assert_allclose(values[~outside], expected[~outside], rtol=tol,
                               atol=tol * (1 + np.abs(expected[~outside]).max()))
