"""Two samples at a time: CasADi's C of a one-sample function rewritten for GCC's vector
extension, one sample in each lane of two doubles (SSE2's 128-bit registers).

CasADi writes an SX function as straight-line code on scalar locals (``casadi_f0``: loads
``a=arg[i]? arg[i][k] : 0``, arithmetic ``a=(b*c)``, comparisons, ``a=(c?x:0)``, calls such as
``sqrt`` and ``atan2``, stores ``if (res[j]!=0) res[j][k]=a``). :func:`vector_source` rewrites
each line for locals of type ``v4`` (``double __attribute__((vector_size(16)))``, the name
kept from four lanes): the arithmetic works lane by lane as it is; a comparison's mask becomes
1.0 or 0.0 (``B2D``), as the scalar ``(a<b)`` does; ``(c?x:0)`` selects x where c is not 0
(NaN is true in both); functions are called lane by lane (the C library's own, so each lane's
value is the scalar code's); loads gather the samples' numbers and stores scatter them.
Anything else in the code, or a work array, and there is no vector version (None, and
:func:`refusal` names the first line it did not know): the map then evaluates every sample
with the scalar code. Nor is there one for code whose calls are
more than :data:`MAX_CALL_SHARE` of its lines: a call per lane costs what the scalar code
does, so the arm's prepare pass (12 sin/cos in 996 lines) ran no faster.

The result is ``casadi_f0_v4(arg, res)``, with ``arg[l]`` and ``res[l]`` the argument and result
arrays of lane l's sample (every input non-null). Each lane's arithmetic is the scalar code's,
operation for operation, in IEEE double (without ``-mfma`` the same numbers to the bit); the
compiler's fused multiply-adds may be placed differently from the scalar build's, so with them
results agree to the rounding.

Measured (the arm's Gauss-Newton pass at N = 10,240, one thread, interleaved in one process):
two lanes 1.55 against 2.6 ms (41 % faster; 2,740 instructions a sample against 3,752 with
four); four lanes (AVX2) were no faster than the scalar code, their gathers and spilled
32-byte locals eating the saved arithmetic.
"""

from __future__ import annotations

import re

LANES = 2
"""Samples evaluated together (two doubles: one SSE2 register; module docstring)."""

MAX_CALL_SHARE = 0.005
"""Largest share of the code's lines that are calls (``sqrt``, ``atan2``, ...) for which it is
rewritten: the arm's Gauss-Newton function has 2 in 1,804 lines, its prepare function 12 in
996."""

_A = r"a\d+"
_NUM = r"-?(?:\d+\.\d*|\d*\.\d+|\d+)(?:e[-+]?\d+)?"
_FUNCTIONS = ("sqrt", "sin", "cos", "tan", "exp", "log", "fabs", "asin", "acos", "atan",
              "sinh", "cosh", "tanh", "floor", "ceil", "erf")
_FUNCTIONS2 = ("atan2", "pow", "fmin", "fmax", "fmod", "copysign")

_RULES: list[tuple[re.Pattern[str], str]] = [
    (re.compile(rf"(?P<a>{_A})=(?P<n>{_NUM});"), r"\g<a>=V4(\g<n>);"),
    (re.compile(rf"(?P<a>{_A})=arg\[(?P<i>\d+)\]\? arg\[(?P=i)\]\[(?P<k>\d+)\] : 0;"),
     r"\g<a>=LD(\g<i>,\g<k>);"),
    (re.compile(rf"(?P<a>{_A})=\((?P<b>{_A})(?P<op>[-+*/])(?P<c>{_A})\);"),
     r"\g<a>=(\g<b>\g<op>\g<c>);"),
    (re.compile(rf"(?P<a>{_A})=\((?P<n>{_NUM})(?P<op>[-+*/])(?P<c>{_A})\);"),
     r"\g<a>=(V4(\g<n>)\g<op>\g<c>);"),
    (re.compile(rf"(?P<a>{_A})=\((?P<b>{_A})(?P<op>[-+*/])(?P<n>{_NUM})\);"),
     r"\g<a>=(\g<b>\g<op>V4(\g<n>));"),
    (re.compile(rf"(?P<a>{_A})=\(-(?P<b>{_A})\);"), r"\g<a>=(-\g<b>);"),
    (re.compile(rf"(?P<a>{_A})=(?P<b>{_A});"), r"\g<a>=\g<b>;"),
    (re.compile(rf"(?P<a>{_A})=casadi_sq\((?P<b>{_A})\);"), r"\g<a>=(\g<b>*\g<b>);"),
    (re.compile(rf"(?P<a>{_A})=\((?P<b>{_A})(?P<op><=|>=|<|>|==|!=)(?P<c>{_A})\);"),
     r"\g<a>=B2D(\g<b>\g<op>\g<c>);"),
    (re.compile(rf"(?P<a>{_A})=\(!(?P<b>{_A})\);"), r"\g<a>=B2D(\g<b>==V4(0.));"),
    (re.compile(rf"(?P<a>{_A})=\((?P<b>{_A})&&(?P<c>{_A})\);"),
     r"\g<a>=B2D((\g<b>!=V4(0.))&(\g<c>!=V4(0.)));"),
    (re.compile(rf"(?P<a>{_A})=\((?P<b>{_A})\|\|(?P<c>{_A})\);"),
     r"\g<a>=B2D((\g<b>!=V4(0.))|(\g<c>!=V4(0.)));"),
    (re.compile(rf"(?P<a>{_A})=\((?P<c>{_A})\?(?P<x>{_A}):0\);"), r"\g<a>=SEL(\g<c>,\g<x>);"),
    (re.compile(rf"(?P<a>{_A})=(?P<f>{'|'.join(_FUNCTIONS)})\((?P<b>{_A})\);"),
     r"\g<a>=F1(\g<f>,\g<b>);"),
    (re.compile(rf"(?P<a>{_A})=(?P<f>{'|'.join(_FUNCTIONS2)})\((?P<b>{_A}),(?P<c>{_A})\);"),
     r"\g<a>=F2(\g<f>,\g<b>,\g<c>);"),
    (re.compile(rf"if \(res\[(?P<j>\d+)\]!=0\) res\[(?P=j)\]\[(?P<k>\d+)\]=(?P<b>{_A});"),
     r"if (res[0][\g<j>]!=0) ST(\g<j>,\g<k>,\g<b>);"),
    (re.compile(r"return 0;"), r"return 0;"),
]
"""Each line shape of CasADi's code and its rewrite (a line of no shape here: no rewrite)."""


def _prelude(lanes: int) -> str:
    """The vector type, ``lanes`` doubles, and the macros the rewritten lines use."""

    def each(fmt: str) -> str:
        return ", ".join(fmt.format(lane=lane) for lane in range(lanes))

    return (
        "#if defined(__GNUC__) || defined(__clang__)\n"
        "#define CASADI_CALIB_SIMD 1\n"
        f"typedef casadi_real v4 __attribute__((vector_size({lanes} * sizeof(casadi_real))));\n"
        f"typedef long long v4i __attribute__((vector_size({lanes} * sizeof(long long))));\n"
        f"#define V4(x) ((v4){{{each('(x)')}}})\n"
        "#define B2D(m) ((v4)((v4i)(m) & (v4i)V4(1.)))\n"
        "#define SEL(c, x) ((v4)((v4i)(x) & (v4i)((c) != V4(0.))))\n"
        f"#define F1(f, x) ((v4){{{each('f((x)[{lane}])')}}})\n"
        f"#define F2(f, x, y) ((v4){{{each('f((x)[{lane}], (y)[{lane}])')}}})\n"
        f"#define LD(i, k) ((v4){{{each('arg[{lane}][i][k]')}}})\n"
        f"#define ST(j, k, x) ({each('res[{lane}][j][k] = (x)[{lane}]')})\n"
    )


_HEAD = re.compile(
    r"static int casadi_f0\(const casadi_real\*\* arg, casadi_real\*\* res, "
    r"casadi_int\* iw, casadi_real\* w, int mem\) \{\n"
)


def _body(one_sample: str) -> list[str] | None:
    """The lines of ``casadi_f0``'s body in CasADi's code, or None."""
    head = _HEAD.search(one_sample)
    if head is None:
        return None
    end = one_sample.find("\n}\n", head.end())
    return None if end < 0 else one_sample[head.end() : end].split("\n")


def _rewrite(one_sample: str, n_in: int, n_out: int) -> tuple[str | None, str | None]:
    """(``casadi_f0_v4``'s C, None), or (None, why there is none: the first line of CasADi's
    code not of a known shape, quoted, or the calls' share)."""
    body = _body(one_sample)
    if body is None:
        found = next((line for line in one_sample.split("\n") if "casadi_f0(" in line), None)
        return None, ("no casadi_f0 of the expected signature and body (its first line: "
                      f"{found!r})")
    out = []
    for number, line in enumerate(body, 1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("casadi_real ") and text.endswith(";"):
            names = [n.strip() for n in text[len("casadi_real ") : -1].split(",")]
            if not all(re.fullmatch(_A, n) for n in names):
                return None, f"line {number} of casadi_f0 declares other than locals: {text!r}"
            out.append("  v4 " + ", ".join(names) + ";")
            continue
        for pattern, replacement in _RULES:
            if pattern.fullmatch(text):
                out.append("  " + pattern.sub(replacement, text))
                break
        else:
            return None, f"line {number} of casadi_f0 is of no known shape: {text!r}"
    code = "\n".join(out)
    calls = code.count("=F1(") + code.count("=F2(")
    if calls > MAX_CALL_SHARE * len(out):
        return None, (f"{calls} calls in {len(out)} lines, above MAX_CALL_SHARE "
                      f"{MAX_CALL_SHARE} (a call per lane costs what the scalar code does)")
    signature = (f"static int casadi_f0_v4(const casadi_real* (*arg)[{max(n_in, 1)}], "
                 f"casadi_real* (*res)[{max(n_out, 1)}])")
    return _prelude(LANES) + signature + " {\n" + code + "\n}\n#endif\n", None


def vector_source(one_sample: str, n_in: int, n_out: int) -> str | None:
    """C of ``casadi_f0_v4`` (module docstring) from CasADi's code of a one-sample function
    with ``n_in`` inputs and ``n_out`` outputs, or None when a line is not of a known shape or
    calls are too large a share (:func:`refusal` says which)."""
    return _rewrite(one_sample, n_in, n_out)[0]


def refusal(one_sample: str, n_in: int, n_out: int) -> str | None:
    """Why :func:`vector_source` gives no rewrite of ``one_sample`` (None: it gives one): the
    first line of CasADi's code it does not know, quoted with its number in ``casadi_f0``, or
    the share of calls. A CasADi whose code changed shape makes every map fall back to the
    scalar code, about 40 % slower on the arm, without an error: the tests ask this of the
    arm's own function (``tests/engine/native/test_maploop.py``)."""
    return _rewrite(one_sample, n_in, n_out)[1]
