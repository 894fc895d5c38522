"""C99 export of an explicit law: the feasible-set test, the search-tree descent and the affine laws.

The generated code has no dynamic memory, no recursion and no library calls; every loop is bounded by a
compile-time constant (the feasible-set rows, the tree depth, nθ and the outputs). The output is a pure
function of the input data, so the same law always gives byte-identical files.
"""

from __future__ import annotations

import math
import pathlib
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ._settings import C_FLOAT_MEMBERSHIP_TOL, EVAL_DROP_TOL, EVAL_GROUP_TOL, MEMBERSHIP_TOL
from .tree import SearchTree, _affine, law_arrays, split_bounds

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
#: Numbers per line of an initialiser, to keep the files readable in a diff.
_PER_LINE = 6
#: Tree levels written as nested if/else in one generated Python function; a deeper subtree becomes a
#: function of its own (the parser allows 100 indentation levels).
_NESTED_DEPTH = 64


def _literal_formatter(float_type: str):
    if float_type == "double":
        # repr is the shortest string that reads back to the same double.
        return lambda x: repr(float(x))
    if float_type == "float":
        # Nine significant digits read back to the same float; the suffix keeps the literal single.
        def single(x: float) -> str:
            text = f"{float(np.float32(x)):.9g}"
            return (text if ("." in text or "e" in text) else text + ".0") + "f"

        return single
    raise ValueError(f"float_type must be 'double' or 'float', got {float_type!r}")


def _initialiser(array: np.ndarray, literal, indent: str = "    ") -> str:
    """A C initialiser for a 1-, 2- or 3-D array, innermost rows wrapped at _PER_LINE entries."""
    if array.ndim == 1:
        items = [literal(x) for x in array.tolist()]
        lines = [", ".join(items[i:i + _PER_LINE]) for i in range(0, len(items), _PER_LINE)]
        if len(lines) <= 1:
            return "{" + (lines[0] if lines else "") + "}"
        return "{\n" + ",\n".join(indent + "    " + line for line in lines) + "\n" + indent + "}"
    inner = [_initialiser(sub, literal, indent + "    ") for sub in array]
    return "{\n" + ",\n".join(indent + "    " + text for text in inner) + "\n" + indent + "}"


def _child_type(tree: SearchTree) -> str:
    values = np.concatenate([tree.left, tree.right, [tree.root]])
    return "int16_t" if values.min() >= -(2**15) and values.max() < 2**15 else "int32_t"


def export_c(
    folder: str | pathlib.Path,
    name: str,
    tree: SearchTree,
    laws_K: np.ndarray,
    laws_k: np.ndarray,
    A_F: np.ndarray,
    b_F: np.ndarray,
    *,
    float_type: str = "double",
) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``name.h`` and ``name.c`` into ``folder``; returns their paths.

    Parameters
    ----------
    tree:
        The search tree; its leaves index the laws.
    laws_K, laws_k:
        The applied laws u = K_j θ + k_j, shape (n_laws, n_out, nθ) and (n_laws, n_out).
    A_F, b_F:
        The feasible set {θ : A_F θ ≤ b_F} with rows of unit norm in the scaled parameter, so that the
        slack MEMBERSHIP_TOL (C_FLOAT_MEMBERSHIP_TOL in single precision) applies to every row. When
        the tree tests F itself (``tree.outside``), only the single-coordinate rows are used here, and
        the tree's rows keep the slack they were built with, in float too.
    float_type:
        "double" or "float": the type ``<name>_float`` of θ, of u and of every table.

    The entry point is ``int <name>_evaluate(const <name>_float *theta, <name>_float *out)``: it
    writes u(θ) to ``out[0 .. n_out-1]`` and returns 0 when θ lies in the feasible set, and returns 1,
    leaving ``out`` untouched, when it does not (a NaN entry in θ counts as outside).
    """
    if not _IDENTIFIER.match(name):
        raise ValueError(f"name must be a C identifier, got {name!r}")
    literal = _literal_formatter(float_type)
    K, k, A_F, b_F = law_arrays(tree, laws_K, laws_k, A_F, b_F)
    ntheta = tree.ntheta
    n_laws, n_out = K.shape[:2]
    for label, values in (("laws_K", K), ("laws_k", k), ("A_F", A_F), ("b_F", b_F),
                          ("tree normal", tree.normal), ("tree offset", tree.offset)):
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{label} has non-finite entries, which C99 literals cannot express")

    tol = C_FLOAT_MEMBERSHIP_TOL if float_type == "float" else MEMBERSHIP_TOL
    lower_bound, upper_bound, rows_A, rows_bound = split_bounds(A_F, b_F + tol)
    if tree.outside is not None:
        # The tree tests F's general rows itself, below its leaves (build_tree(feasible_set=…)).
        rows_A, rows_bound = rows_A[:0], rows_bound[:0]
    upper = name.upper()
    real = f"{name}_float"
    table_bytes = np.dtype(np.float32 if float_type == "float" else np.float64).itemsize * (
        K.size + k.size + rows_A.size + rows_bound.size + tree.normal.size + tree.offset.size
    ) + np.dtype(np.int16 if _child_type(tree) == "int16_t" else np.int32).itemsize * 2 * tree.n_nodes

    header = f"""\
/* {name}.h: explicit control law generated by empc. Do not edit.
 *
 * u = K_j theta + k_j on the leaf j of a binary search tree over the feasible set
 * {{theta : A_F theta <= b_F}}: {n_laws} laws, {tree.n_nodes} tree nodes, depth {tree.depth},
 * {table_bytes} bytes of constant tables.
 */
#ifndef {upper}_H
#define {upper}_H

typedef {float_type} {real};

#define {upper}_N_THETA {ntheta}
#define {upper}_N_OUT {n_out}
#define {upper}_N_LAWS {n_laws}
#define {upper}_DEPTH {tree.depth}

/* Writes u(theta) to out[0 .. {upper}_N_OUT - 1] and returns 0 when theta lies in the feasible set;
 * returns 1 and leaves out untouched otherwise. */
int {name}_evaluate(const {real} *theta, {real} *out);

#endif /* {upper}_H */
"""

    child = _child_type(tree)
    parts = [
        f"/* {name}.c: explicit control law generated by empc. Do not edit. */\n"
        f'#include "{name}.h"\n'
    ]
    if tree.n_nodes:
        parts.append("#include <stdint.h>\n")
    if rows_bound.size:
        parts.append(
            f"\n#define N_F {rows_bound.size}\n\n"
            "/* Feasible set, the rows on more than one coordinate: theta is accepted when\n"
            f" * A_F theta <= F_bound = b_F + {tol!r} (scaled units). */\n"
            f"static const {real} A_F[N_F][{upper}_N_THETA] = {_initialiser(rows_A, literal, '')};\n"
            f"static const {real} F_bound[N_F] = {_initialiser(rows_bound, literal, '')};\n"
        )
    if tree.n_nodes:
        rows = [
            "    {" + _initialiser(a, literal, "") + f", {literal(c)}, {{{lo}, {hi}}}}}"
            for a, c, lo, hi in zip(tree.normal, tree.offset.tolist(), tree.left.tolist(),
                                    tree.right.tolist(), strict=True)
        ]
        parts.append(
            f"\n#define N_NODES {tree.n_nodes}\n\n"
            "/* Node i sends theta to child[0] when a . theta <= c, else to child[1]; a negative child\n"
            " * -(j+1) is the leaf of law j. One record per node keeps a test within one cache line. */\n"
            "static const struct {\n"
            f"    {real} a[{upper}_N_THETA];\n"
            f"    {real} c;\n"
            f"    {child} child[2];\n"
            "} node_table[N_NODES] = {\n" + ",\n".join(rows) + "\n};\n"
        )
    parts.append(
        "\n/* Law j: u_i = bias[j][i] + sum_k gain[j][i][k] theta_k. */\n"
        f"static const {real} gain[{upper}_N_LAWS][{upper}_N_OUT][{upper}_N_THETA] = "
        f"{_initialiser(K, literal, '')};\n"
        f"static const {real} bias[{upper}_N_LAWS][{upper}_N_OUT] = {_initialiser(k, literal, '')};\n"
    )
    intervals = [
        f"theta[{i}] >= {literal(lo)}" if hi == np.inf else
        f"theta[{i}] <= {literal(hi)}" if lo == -np.inf else
        f"theta[{i}] >= {literal(lo)} && theta[{i}] <= {literal(hi)}"
        for i, (lo, hi) in enumerate(zip(lower_bound, upper_bound, strict=True))
        if np.isfinite(lo) or np.isfinite(hi)
    ]
    # Written as !(…) so that a NaN in theta, which fails every comparison, is rejected too.
    bounds = (
        "    /* Bounds on single coordinates of the feasible set, b_F + tolerance folded in. */\n"
        "    if (!(" + "\n          && ".join(intervals) + ")) {\n        return 1;\n    }\n"
        if intervals else ""
    )
    # Every dot product is written out over the locals t0 … t(nθ−1), as nθ is known here. Together
    # with the folded bounds this took EMPSC N_p = 2 from 766 to 356 instructions per call (callgrind).
    def dot(row: str) -> str:
        return " + ".join(f"{row}[{j}] * t{j}" for j in range(ntheta))

    general = (
        "    for (i = 0; i < N_F; ++i) {\n"
        f"        if (!({dot('A_F[i]')} <= F_bound[i])) {{\n"
        "            return 1;\n"
        "        }\n"
        "    }\n"
        if rows_bound.size else ""
    )
    descent = (
        f"    for (d = 0; d < {upper}_DEPTH && node >= 0; ++d) {{\n"
        f"        node = {dot('node_table[node].a')} <= node_table[node].c\n"
        "            ? node_table[node].child[0] : node_table[node].child[1];\n"
        "    }\n"
        if tree.n_nodes
        else ""
    )
    outside = (
        f"    if (node == {-(tree.outside + 1)}) {{\n        return 1;\n    }}\n"
        if tree.outside is not None else ""
    )
    locals_ = "".join(f"    const {real} t{j} = theta[{j}];\n" for j in range(ntheta))
    counters = ", ".join(["i"] + (["d"] if tree.n_nodes else []))
    parts.append(
        f"""
int {name}_evaluate(const {real} *theta, {real} *out)
{{
{locals_}    int {counters};
    int node = {tree.root};

{bounds}{general}{descent}{outside}    node = -node - 1;
    for (i = 0; i < {upper}_N_OUT; ++i) {{
        out[i] = bias[node][i] + {dot('gain[node][i]')};
    }}
    return 0;
}}
"""
    )
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    h_path, c_path = folder / f"{name}.h", folder / f"{name}.c"
    h_path.write_text(header, encoding="ascii")
    c_path.write_text("".join(parts), encoding="ascii")
    return h_path, c_path


# ----------------------------------------------------------------------------------------------------
# Python: the single-point evaluator
# ----------------------------------------------------------------------------------------------------


def _box_extremes(A: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Largest value of each term A_ij θ_j over lower ≤ θ ≤ upper (inf where the box is open)."""
    with np.errstate(invalid="ignore"):
        extremes = np.maximum(A * lower, A * upper)
    return np.where(A == 0.0, 0.0, extremes)


def _significant(A: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Mask of the terms of each row of A kept in the generated Python.

    A term whose reach over the box, |A_ij| max |θ_j|, is at most EVAL_DROP_TOL of its row's total
    reach is the solver's rounding of an exact zero; leaving it out moves the plane by less than that
    fraction of its range over the box. A row that reaches an open side of the box keeps every term.
    """
    reach = np.abs(A) * np.maximum(np.abs(lower), np.abs(upper))
    total = reach.sum(axis=1, keepdims=True)
    return (A != 0.0) & ~((reach <= EVAL_DROP_TOL * total) & np.isfinite(total))


def _conditions(A: np.ndarray, c: np.ndarray, keep: np.ndarray) -> list[str]:
    """Source of  A_i θ ≤ c_i  over the locals t0 … t(nθ−1) for each row, its kept terms only.

    Each row is divided by its largest |A_ik|, so θ_k enters without a product: one multiplication
    less per plane, in a descent that does little else.
    """
    sources = []
    for a, bound, terms in zip(A.tolist(), c.tolist(), keep.tolist(), strict=True):
        kept = [j for j, keep_j in enumerate(terms) if keep_j]
        k = max(kept, key=lambda j: abs(a[j]))
        scale = abs(a[k])
        rest = " + ".join(f"{a[j] / scale!r} * t{j}" for j in kept if j != k)
        limit = bound / scale
        if a[k] > 0:
            sources.append(f"t{k} + {rest} <= {limit!r}" if rest else f"t{k} <= {limit!r}")
        else:
            sources.append(f"{rest} - t{k} <= {limit!r}" if rest else f"{-limit!r} <= t{k}")
    return sources


@dataclass(frozen=True)
class FeasibleSetTest:
    """The test  A_F θ ≤ bound_F  (bound_F = b_F + slack) as both evaluators make it.

    The single-coordinate rows become the box ``lower ≤ θ ≤ upper``. The solver's F repeats facets
    with coefficients that differ in the last digits (22 copies of u_c1 ≤ u_c2 at N_p = 8), so the
    other rows are grouped: the rows i that differ from a representative row r by at most
    e_i ≤ EVAL_GROUP_TOL over the box are tested as one, ``r θ ≤ min_i (bound_i − e_i)``, which implies
    every row of the group (r keeps only its significant terms). Only a θ that fails it is tested row
    by row, so the decision is the exact one for every θ, and a θ in F (its slack exceeds e) never
    takes the slow path.

    Attributes
    ----------
    lower, upper: the box, (nθ,), ±inf where F has no row on a coordinate.
    A, bound: the rows on more than one coordinate.
    fast_A, fast_bound: one row per group (a group of one is its row, exactly).
    groups: the rows of each group, indices into A.
    """

    lower: np.ndarray
    upper: np.ndarray
    A: np.ndarray
    bound: np.ndarray
    fast_A: np.ndarray
    fast_bound: np.ndarray
    groups: tuple[np.ndarray, ...]

    @classmethod
    def of(cls, A_F: np.ndarray, bound_F: np.ndarray, *, box_only: bool = False) -> FeasibleSetTest:
        """The test of {θ : A_F θ ≤ bound_F}; ``box_only`` leaves the general rows out (a tree built
        with the feasible set tests them below its leaves)."""
        lower, upper, A, bound = split_bounds(A_F, bound_F)
        if box_only:
            A, bound = A[:0], bound[:0]
        fast_A, fast_bound, groups = [], [], []
        remaining = np.arange(A.shape[0])
        while remaining.size:
            first = A[remaining[0]]
            rep = np.where(_significant(first[None], lower, upper)[0], first, 0.0)
            excess = _box_extremes(A[remaining] - rep, lower, upper).sum(axis=1)
            close = excess <= EVAL_GROUP_TOL
            if not close[0] or np.count_nonzero(close) == 1:
                # Alone, or not even close to its own significant terms: the row itself, exactly.
                rep, close = first, remaining == remaining[0]
            groups.append(remaining[close])
            fast_A.append(rep)
            fast_bound.append(float(np.min(bound[remaining[close]] - excess[close]))
                              if len(groups[-1]) > 1 else float(bound[remaining[0]]))
            remaining = remaining[~close]
        ntheta = A_F.shape[1]
        return cls(lower, upper, A, bound, np.array(fast_A, dtype=float).reshape(-1, ntheta),
                   np.array(fast_bound, dtype=float), tuple(groups))

    def contains(self, thetas: np.ndarray) -> np.ndarray:
        """Which rows of ``thetas`` (k, nθ) pass the test; a NaN entry fails it."""
        inside = np.all((thetas >= self.lower) & (thetas <= self.upper), axis=1)
        if self.fast_A.size:
            # An infinite entry, already outside the box, may make inf·0 = NaN in a product here.
            with np.errstate(invalid="ignore"):
                passed = np.all(thetas @ self.fast_A.T <= self.fast_bound, axis=1)
            doubt = np.flatnonzero(inside & ~passed)
            inside[doubt] = np.all(thetas[doubt] @ self.A.T <= self.bound, axis=1)
        return inside

    def source(self) -> str:
        """Statements that ``return None`` unless the locals t0 … t(nθ−1) pass the test."""
        lower, upper = self.lower.tolist(), self.upper.tolist()
        intervals = [
            f"{lo!r} <= t{j}" if hi == np.inf else f"t{j} <= {hi!r}" if lo == -np.inf else
            f"{lo!r} <= t{j} and t{j} <= {hi!r}"
            for j, (lo, hi) in enumerate(zip(lower, upper, strict=True))
            if np.isfinite(lo) or np.isfinite(hi)
        ]
        # ``not (…)`` rejects a NaN, which fails every comparison. Not chained (lo <= t <= hi): the
        # interpreter fuses a float comparison with a conditional jump, not with a chain's jump.
        lines = [f"    if not ({' and '.join(intervals)}):\n        return None\n"] if intervals else []
        for rep, fast, group in zip(self.fast_A, self.fast_bound.tolist(), self.groups, strict=True):
            exact = " and ".join(f"{_affine(self.A[i].tolist())} <= {float(self.bound[i])!r}"
                                 for i in group.tolist())
            if group.size == 1:
                lines.append(f"    if not ({exact}):\n        return None\n")
            else:
                first = _conditions(rep[None], np.array([fast]), rep[None] != 0.0)[0]
                # "if …: pass" keeps the jump after the fast test short (see python_source).
                lines.append(f"    if {first}:\n        pass\n    elif not ({exact}):\n        return None\n")
        return "".join(lines)


def _output(gains: list[float], bias: float) -> str:
    """Source of  u_i = bias + Σ_j gains_j t_j,  summed left to right, the zero gains left out, and
    without the operations that cannot change a bit of the sum: a bias of -0.0 (x + -0.0 is x for
    every x, and most saturated laws have one) and a product by 1.0."""
    terms = [] if bias == 0.0 and math.copysign(1.0, bias) < 0 else [repr(bias)]
    terms += [f"t{j}" if a == 1.0 else f"{a!r} * t{j}" for j, a in enumerate(gains) if a != 0.0]
    return " + ".join(terms) or repr(bias)


def python_evaluator(source: str) -> Callable[[Sequence[float] | np.ndarray],
                                              tuple[float, ...] | np.ndarray | None]:
    """Compile the :func:`python_source` of a law into its single-point function  θ ↦ u  (or None).

    θ may be a list, a tuple or a 1-D ndarray of nθ numbers (an ndarray is read with one ``tolist``,
    as numpy scalars make Python arithmetic several times slower); a NaN entry counts as outside. A
    call allocates nothing but Python floats and the result.
    """
    namespace = {"ndarray": np.ndarray, "empty": np.empty}
    exec(compile(source, "<explicit law>", "exec"), namespace)
    return namespace["f"]


def python_source(
    tree: SearchTree,
    laws_K: np.ndarray,
    laws_k: np.ndarray,
    A_F: np.ndarray,
    bound_F: np.ndarray,
    *,
    as_array: bool = False,
) -> str:
    """Source of the single-point law  f(θ) = K_j θ + k_j, or None when  A_F θ ≤ bound_F  fails.

    ``bound_F`` is b_F plus the slack the caller allows; u is a tuple of floats, or a new 1-D ndarray
    with ``as_array``; :func:`python_evaluator` compiles the source. It unpacks θ into locals
    t0 … t(nθ−1), makes the :class:`FeasibleSetTest`, descends the tree as nested ``if``/``else``
    over :func:`_conditions` and returns the leaf's law written out, every number a literal. Against
    the previous generator (all 22 rows of F tested, planes with every term, a list turned into an
    ndarray) this took ``law(σ)`` on EMPSC N_p = 8 from 3.3 to 1.4 µs, the F grouping accounting
    for most of it, the dropped terms and the division by a coefficient for ~9 % (one loaded core,
    best of 300 passes). The code is laid out for CPython 3.11's specialised float comparisons
    (short conditional jumps, no chained comparisons) and the leaves skip the additions of -0.0
    and products by 1.0: 18.6 k → 17.2 k instructions per call (callgrind), same bits.
    """
    K, k, A_F, bound_F = law_arrays(tree, laws_K, laws_k, A_F, bound_F)
    feasible = FeasibleSetTest.of(A_F, bound_F, box_only=tree.outside is not None)
    coords = ", ".join(f"t{j}" for j in range(tree.ntheta))
    # A wrong length is named here (a try costs nothing in Python ≥ 3.11), for law(θ) and law.point.
    head = (
        f"def f(theta):\n    try:\n"
        f"        {coords}, = theta.tolist() if isinstance(theta, ndarray) else theta\n"
        "    except ValueError:\n"
        f"        raise ValueError(f'theta must have {tree.ntheta} entries, got {{len(theta)}}') from None\n"
        + feasible.source()
    )

    def leaf(law: int) -> list[str]:
        if law == tree.outside:
            return ["return None"]
        values = [_output(K[law, i].tolist(), float(k[law, i])) for i in range(K.shape[1])]
        if not as_array:
            return [f"return ({', '.join(values)},)"]
        # Filled in place: 40 ns less than array((…)) at two outputs, which first builds a tuple
        # and has numpy discover its type and shape.
        return [f"u = empty({len(values)})", *(f"u[{i}] = {value}" for i, value in enumerate(values)),
                "return u"]

    conditions = _conditions(tree.normal, tree.offset,
                             _significant(tree.normal, feasible.lower, feasible.upper))
    functions: list[str] = []

    def far(node: int) -> bool:
        """Whether the left subtree of ``node`` is more than a node over two leaves, too long for
        a conditional jump over it to be short."""
        left = int(tree.left[node])
        return left >= 0 and max(int(tree.left[left]), int(tree.right[left])) >= 0

    def nested(root: int, indent: int) -> list[str]:
        """The subtree at ``root`` as nested if/else; subtrees deeper than _NESTED_DEPTH become
        functions of their own, which keeps the nesting within the parser's limit at any depth."""
        lines: list[str] = []
        # Pending work, last first: a subtree (node, indentation) or a finished line ("else:").
        pending: list[tuple[int, int] | str] = [(root, indent)]
        while pending:
            item = pending.pop()
            if isinstance(item, str):
                lines.append(item)
                continue
            node, level = item
            pad = "    " * level
            if node < 0:
                lines += [pad + statement for statement in leaf(-node - 1)]
            elif level - indent >= _NESTED_DEPTH:
                functions.append(f"def n{node}({coords}):\n" + "\n".join(nested(node, 1)) + "\n")
                lines.append(pad + f"return n{node}({coords})")
            elif far(node):
                # CPython 3.11 fuses a float comparison with the conditional jump after it only when
                # that jump is short (no EXTENDED_ARG), and an if/else jumps over its whole left
                # subtree: near the root every node compared generic objects. Written as
                # "if …: pass / else: right", then the left subtree, the conditional jump skips
                # one unconditional jump, which carries the distance (EMPSC N_p = 8: about 950 of
                # 18 600 instructions per call less, callgrind).
                lines += [pad + f"if {conditions[node]}:", pad + "    pass", pad + "else:"]
                pending += [(int(tree.left[node]), level), (int(tree.right[node]), level + 1)]
            else:
                lines.append(pad + f"if {conditions[node]}:")
                pending += [(int(tree.right[node]), level + 1), pad + "else:",
                            (int(tree.left[node]), level + 1)]
        return lines

    body = head + "\n".join(nested(tree.root, 1)) + "\n"
    return "\n".join(functions) + "\n" + body
