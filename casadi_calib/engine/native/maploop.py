"""C of a function mapped over samples as one plain loop, in place of the code CasADi writes for
``Function.map(name, "serial", n, same, reduced)``.

CasADi's map gives its ``same`` inputs to the samples by copying them once per sample
(``repmat``), and sums its ``reduced`` outputs after the loop from a work array holding every
sample's (``repsum``): for the arm's Gauss-Newton function, 129 numbers a sample written and read
back (1 MB a 512-sample chunk, more than the core's fast caches hold). Here every sample gets
the same input's pointer, and its summed outputs are added into one accumulator as soon as they
are made, in sample order from 0 as ``repsum`` adds them: the same numbers to the bit.

The one-sample function's own code is CasADi's (:func:`loop_source` takes it as generated); the
loop calls its static entry (``casadi_f0``) and exports what ``casadi.external`` loads under the
mapped name: the call, ``_n_in/_n_out``, ``_name_in/_name_out``, ``_sparsity_in/_sparsity_out``
(the map's), ``_work``/``_work_bytes``, ``_checkout/_release/_incref/_decref`` and
``_default_in``; and ``<name>_chunks`` (:data:`CHUNKS_SIGNATURE`), which runs the map over the
chunks of a whole pass in one call, claiming them one at a time from a shared counter, so that
a pass costs one call a thread instead of one a chunk (each about 25 us of Python:
:class:`~casadi_calib.engine.evaluation.Chunked`). Where :mod:`.simd` can rewrite the
one-sample code for lanes of samples, the loop runs the samples that many at a time through it
and the rest through ``casadi_f0``, adding every sample's summed outputs in sample order all
the same."""

from __future__ import annotations

import re
from collections.abc import Sequence

import casadi as ca

from casadi_calib.engine.native import simd

VERSION = "loop 4"
"""Part of a map's cache key (:meth:`~casadi_calib.engine.native.codegen.MapSpec.identity`): a
change of the loop's code is a new entry."""

_WORK = re.compile(
    r"int (?P<name>\w+)_work\(casadi_int \*sz_arg, casadi_int\* sz_res, casadi_int \*sz_iw, "
    r"casadi_int \*sz_w\) \{\n"
    r"  if \(sz_arg\) \*sz_arg = (?P<arg>\d+);\n  if \(sz_res\) \*sz_res = (?P<res>\d+);\n"
    r"  if \(sz_iw\) \*sz_iw = (?P<iw>\d+);\n  if \(sz_w\) \*sz_w = (?P<w>\d+);\n"
)


_SQ = "\ncasadi_real casadi_sq(casadi_real x) { return x*x;}\n"
"""CasADi's square, which its code calls for every ``x^2``: with external linkage gcc -O1 does
not inline it, and each call spills the live floating-point registers (the arm's Gauss-Newton
function: 570 instructions a sample of 4,290). Made static, it is inlined; the same ``x*x``."""


CHUNKS_SIGNATURE = (
    "const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
    "const long long* arg_step, const long long* res_step, long long* next, long long chunks"
)
"""``<name>_chunks``: ``arg``, ``res``, ``iw``, ``w`` as for the map (its work sizes), the map's
own inputs and outputs pointing at chunk 0; while the counter ``*next`` (taken atomically) is
below ``chunks``, chunk c is mapped with input i at ``arg[i] + c * arg_step[i]`` and output j at
``res[j] + c * res_step[j]`` (a step 0: the same numbers, or scratch, for every chunk). Returns
1 if a chunk failed, else 0."""


def _chunks_source(name: str, n_in: int, n_out: int) -> list[str]:
    """C of ``<name>_chunks`` (:data:`CHUNKS_SIGNATURE`), where the compiler has atomics."""
    return [
        "#if defined(__GNUC__) || defined(__clang__)",
        f"CASADI_SYMBOL_EXPORT int {name}_chunks({CHUNKS_SIGNATURE}) {{",
        f"  const casadi_real* in0[{max(n_in, 1)}];",
        f"  casadi_real* out0[{max(n_out, 1)}];",
        "  long long c;",
        "  casadi_int i;",
        f"  for (i = 0; i < {n_in}; ++i) in0[i] = arg[i];",
        f"  for (i = 0; i < {n_out}; ++i) out0[i] = res[i];",
        "  while ((c = __atomic_fetch_add(next, 1, __ATOMIC_RELAXED)) < chunks) {",
        f"    for (i = 0; i < {n_in}; ++i) arg[i] = in0[i] ? in0[i] + c * arg_step[i] : 0;",
        f"    for (i = 0; i < {n_out}; ++i) res[i] = out0[i] ? out0[i] + c * res_step[i] : 0;",
        f"    if ({name}(arg, res, iw, w, 0)) return 1;",
        "  }",
        "  return 0;",
        "}",
        "#endif",
    ]


def _lanes(
    name: str, n: int, n_in: int, n_out: int, nnz_in: Sequence[int], nnz_out: Sequence[int],
    same: Sequence[int], offsets: dict[int, int], acc: int,
) -> list[str]:
    """The map's loop over the samples :data:`.simd.LANES` at a time through ``casadi_f0_v4``
    (:mod:`.simd`), before the scalar loop takes the rest: each lane's inputs and outputs as
    the scalar loop's for its sample (absent inputs read zeros), its summed outputs added into
    the sums lane by lane, in sample order, as the scalar loop adds them."""
    lanes = simd.LANES
    step = []
    for i in range(n_in):
        if i in same:
            step.append(f"        argv[l][{i}] = arg[{i}] ? arg[{i}] : {name}_zeros;")
        else:
            step.append(f"        argv[l][{i}] = arg[{i}] ? arg[{i}] + (i + l) * {nnz_in[i]} "
                        f": {name}_zeros;")
    for j in range(n_out):
        if j in offsets:
            step.append(f"        resv[l][{j}] = onev[l] + {offsets[j]};")
        else:
            step.append(f"        resv[l][{j}] = res[{j}] ? res[{j}] + (i + l) * {nnz_out[j]} "
                        ": 0;")
    add = [f"      for (l = 0; l < {lanes}; ++l) for (k = 0; k < {acc}; ++k) "
           "sum[k] += onev[l][k];"] if acc else []
    return [
        "#ifdef CASADI_CALIB_SIMD",
        "  {",
        f"    const casadi_real* argv[{lanes}][{max(n_in, 1)}];",
        f"    casadi_real* resv[{lanes}][{max(n_out, 1)}];",
        f"    casadi_real onev[{lanes}][{max(acc, 1)}];",
        "    casadi_int l;",
        f"    for (; i + {lanes} <= {n}; i += {lanes}) {{",
        f"      for (l = 0; l < {lanes}; ++l) {{",
        *step,
        "      }",
        "      if (casadi_f0_v4(argv, resv)) return 1;",
        *add,
        "    }",
        "  }",
        "#endif",
    ]


def _work_sizes(source: str, name: str) -> tuple[int, int, int, int] | None:
    """The work sizes (arg, res, iw, w) that CasADi's code for ``name`` declares."""
    for match in _WORK.finditer(source):
        if match["name"] == name:
            return int(match["arg"]), int(match["res"]), int(match["iw"]), int(match["w"])
    return None


def _array(values: Sequence[int]) -> str:
    return "{" + ", ".join(str(v) for v in values) + "}"


def _sparsity(sp: ca.Sparsity) -> list[int]:
    """CasADi's compressed form, ``{rows, columns, 1}`` when dense (as its own code writes)."""
    return [sp.size1(), sp.size2(), 1] if sp.is_dense() else list(sp.compress())


def _switch(items: Sequence[str], default: str) -> str:
    cases = "".join(f"    case {i}: return {item};\n" for i, item in enumerate(items))
    return f"  switch (i) {{\n{cases}    default: return {default};\n  }}\n"


def _forward(fname: str) -> str:
    """The exported call of CasADi's code for ``fname``, forwarding to its static ``casadi_f0``."""
    return (
        f"int {fname}(const casadi_real** arg, casadi_real** res, casadi_int* iw, "
        f"casadi_real* w, int mem){{\n  return casadi_f0(arg, res, iw, w, mem);\n}}"
    )


def _first(one_sample: str, part: str) -> str | None:
    """The first line of ``one_sample`` that holds ``part``."""
    return next((line for line in one_sample.split("\n") if part in line), None)


def refusals(one_sample: str, fname: str) -> list[str]:
    """What of CasADi's code of the one-sample function ``fname`` the loop relies on and does
    not find, each with the line found instead (empty: all there). The first two make
    :func:`loop_source` give None (the map's own code, with its copies, is compiled instead);
    the third leaves ``casadi_sq`` an external call that gcc -O1 does not inline (:data:`_SQ`).
    None is an error: the tests ask this of the arm's own function
    (``tests/engine/native/test_maploop.py``)."""
    out = []
    if _forward(fname) not in one_sample:
        out.append(f"the exported call {fname}(...) forwarding to casadi_f0 (found: "
                   f"{_first(one_sample, f'int {fname}(')!r})")
    if _work_sizes(one_sample, fname) is None:
        out.append(f"{fname}_work declaring four work sizes (found: "
                   f"{_first(one_sample, f'{fname}_work(')!r})")
    if "casadi_sq(" in one_sample and _SQ not in one_sample:
        out.append(f"casadi_sq defined as {_SQ.strip()!r} (found: "
                   f"{_first(one_sample, 'casadi_sq(casadi_real')!r})")
    return out


def loop_source(
    one_sample: str,
    function: ca.Function,
    name: str,
    n: int,
    same: Sequence[int],
    reduced: Sequence[int],
    signature: tuple[list[ca.Sparsity], list[ca.Sparsity]],
) -> str | None:
    """C (without the C++ guards) of ``function`` mapped over ``n`` samples under ``name``, from
    ``one_sample``, CasADi's code of ``function`` (``CodeGenerator.dump``), and the map's
    input and output sparsities; None when that code does not have the shape this relies on
    (its exported call forwarding to ``casadi_f0``, and its work sizes: :func:`refusals` says
    which), or when ``name`` is the function's own."""
    fname = function.name()
    sizes = _work_sizes(one_sample, fname)
    if name == fname or _forward(fname) not in one_sample or sizes is None:
        return None
    sz_arg, sz_res, sz_iw, sz_w = sizes
    one_sample = one_sample.replace(_SQ, "\nstatic " + _SQ.lstrip("\n"), 1)
    n_in, n_out = function.n_in(), function.n_out()
    nnz_in = [function.nnz_in(i) for i in range(n_in)]
    nnz_out = [function.nnz_out(j) for j in range(n_out)]
    offsets, acc = {}, 0
    for j in reduced:
        offsets[j] = acc
        acc += nnz_out[j]
    ins, outs = signature
    vector = simd.vector_source(one_sample, n_in, n_out)
    lanes = _lanes(name, n, n_in, n_out, nnz_in, nnz_out, same, offsets, acc) if vector else []
    lines = [f"/* {name}: {fname} over {n} samples (casadi_calib.engine.native.maploop) */"]
    if vector:
        lines.append(vector)
        lines.append(f"static const casadi_real {name}_zeros[{max([*nnz_in, 1])}] = {{0}};")
    for i, sp in enumerate(ins):
        lines.append(f"static const casadi_int {name}_in{i}[] = {_array(_sparsity(sp))};")
    for j, sp in enumerate(outs):
        lines.append(f"static const casadi_int {name}_out{j}[] = {_array(_sparsity(sp))};")
    step = []
    for i in range(n_in):
        if i in same:
            step.append(f"    arg1[{i}] = arg[{i}];")
        else:
            step.append(f"    arg1[{i}] = arg[{i}] ? arg[{i}] + i * {nnz_in[i]} : 0;")
    for j in range(n_out):
        if j in offsets:
            step.append(f"    res1[{j}] = one + {offsets[j]};")
        else:
            step.append(f"    res1[{j}] = res[{j}] ? res[{j}] + i * {nnz_out[j]} : 0;")
    copy_out = [
        f"  if (res[{j}]) for (k = 0; k < {nnz_out[j]}; ++k) res[{j}][k] = sum[{offsets[j]} + k];"
        for j in reduced
    ]
    accumulate = [f"    for (k = 0; k < {acc}; ++k) sum[k] += one[k];"] if acc else []
    sig = "const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem"
    work = "casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w"
    names_in = [f'"{function.name_in(i)}"' for i in range(n_in)]
    names_out = [f'"{function.name_out(j)}"' for j in range(n_out)]
    lines += [
        f"CASADI_SYMBOL_EXPORT int {name}({sig}) {{",
        f"  const casadi_real** arg1 = arg + {n_in};",
        f"  casadi_real** res1 = res + {n_out};",
        f"  casadi_real* sum = w + {sz_w};",
        f"  casadi_real* one = sum + {acc};",
        "  casadi_int i, k;",
        "  (void)k; (void)one; (void)mem;",
        f"  for (k = 0; k < {acc}; ++k) sum[k] = 0;",
        "  i = 0;",
        *lanes,
        f"  for (; i < {n}; ++i) {{",
        *step,
        "    if (casadi_f0(arg1, res1, iw, w, 0)) return 1;",
        *accumulate,
        "  }",
        *copy_out,
        "  return 0;",
        "}",
        f"CASADI_SYMBOL_EXPORT int {name}_checkout(void) {{ return 0; }}",
        f"CASADI_SYMBOL_EXPORT void {name}_release(int mem) {{ (void)mem; }}",
        f"CASADI_SYMBOL_EXPORT void {name}_incref(void) {{}}",
        f"CASADI_SYMBOL_EXPORT void {name}_decref(void) {{}}",
        f"CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return {n_in}; }}",
        f"CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return {n_out}; }}",
        f"CASADI_SYMBOL_EXPORT casadi_real {name}_default_in(casadi_int i) {{",
        "  (void)i;\n  return 0;\n}",
        f"CASADI_SYMBOL_EXPORT const char* {name}_name_in(casadi_int i) {{",
        _switch(names_in, "0") + "}",
        f"CASADI_SYMBOL_EXPORT const char* {name}_name_out(casadi_int i) {{",
        _switch(names_out, "0") + "}",
        f"CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{",
        _switch([f"{name}_in{i}" for i in range(n_in)], "0") + "}",
        f"CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{",
        _switch([f"{name}_out{j}" for j in range(n_out)], "0") + "}",
    ]
    lines += _chunks_source(name, n_in, n_out)
    totals = (n_in + sz_arg, n_out + sz_res, sz_iw, sz_w + 2 * acc)
    for suffix, units in (
        ("work", ("", "", "", "")),
        (
            "work_bytes",
            (
                "*sizeof(const casadi_real*)",
                "*sizeof(casadi_real*)",
                "*sizeof(casadi_int)",
                "*sizeof(casadi_real)",
            ),
        ),
    ):
        lines += [
            f"CASADI_SYMBOL_EXPORT int {name}_{suffix}({work}) {{",
            f"  if (sz_arg) *sz_arg = {totals[0]}{units[0]};",
            f"  if (sz_res) *sz_res = {totals[1]}{units[1]};",
            f"  if (sz_iw) *sz_iw = {totals[2]}{units[2]};",
            f"  if (sz_w) *sz_w = {totals[3]}{units[3]};",
            "  return 0;",
            "}",
        ]
    return one_sample + "\n" + "\n".join(lines) + "\n"
