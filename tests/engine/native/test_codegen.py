"""Compiled residuals: agreement with the virtual machine, the cache, fallbacks, export."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.engine.native import codegen
from casadi_calib.engine.native.codegen import LAST_BUILD, CompileError, compile_functions
from casadi_calib.engine.parameters import SE3Block
from casadi_calib.engine.problem import Problem
from casadi_calib.engine.residuals import Noise, Residual, huber
from casadi_calib.errors import InputError

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")
SIGMA = np.array([5e-4, 5e-4, 5e-4, 1e-3, 1e-3, 1e-3])


def _chain_residual(v: dict, d: ca.SX) -> ca.SX:
    wb, ae, wt = (ca.reshape(d[16 * k : 16 * (k + 1)], 4, 4) for k in range(3))
    return lie.pose_error(ca.mtimes([wb, v["T_ba"], ae, v["T_et"]]), wt)


def chain(backend: str = "auto", loss: object = None) -> Problem:
    extra = {"loss": loss} if loss is not None else {}
    term = Residual("tool", ("T_ba", "T_et"), 48, 6, _chain_residual, Noise(sigma=SIGMA), **extra)  # type: ignore[arg-type]
    return Problem([SE3Block("T_ba"), SE3Block("T_et")], [term], backend=backend)


def chain_data(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = lie.se3_exp(np.column_stack([rng.normal(size=(3 * n, 3)), rng.uniform(-2, 2, (3 * n, 3))]))
    return T.transpose(0, 2, 1).reshape(n, 48)


def test_compiled_and_virtual_machine_agree_to_1e12() -> None:
    rng = np.random.default_rng(0)
    n = 7
    compiled = chain("compiled", huber()).mapped_functions(((n, True, False),))["tool"]
    vm = chain("vm", huber()).mapped_functions(((n, True, False),))["tool"]
    # the Gauss-Newton sums with the per-sample residual report; the robust sandwich
    pairs = [(compiled.gauss_newton, vm.gauss_newton), (compiled.sandwich, vm.sandwich)]
    assert compiled.cost.class_name() != "External"  # kept for IPOPT's exact Hessian
    for f_c, f_v in pairs:
        assert f_c.class_name() == "External" and f_v.class_name() != "External"
        for _ in range(5):
            # (values of T_ba and T_et, samples, whitening[, mask])
            args = [rng.normal(size=f_v.size_in(i)) for i in range(f_v.n_in())]
            args[0] = np.concatenate(
                [lie.se3_exp(rng.normal(size=6)).ravel(order="F") for _ in range(2)]
            )
            args[1] = chain_data(n, int(rng.integers(1000))).T
            for out_c, out_v in zip(f_c(*args), f_v(*args), strict=True):
                a, b = np.asarray(ca.densify(out_c)), np.asarray(ca.densify(out_v))
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1, np.abs(b).max()))


def test_second_solve_hits_the_cache_and_matches_vm() -> None:
    data = {"tool": chain_data(40, 1)}
    first = chain("compiled").solve(data)
    assert LAST_BUILD.compiled or LAST_BUILD.loaded_from_cache
    second = chain("compiled").solve(data)  # a new Problem: nothing in memory is reused
    # the Gauss-Newton pieces (with the residual report), from the cache
    assert LAST_BUILD.compiled == [] and len(LAST_BUILD.loaded_from_cache) == 1
    vm = chain("vm").solve(data)
    for name in ("T_ba", "T_et"):
        np.testing.assert_allclose(second[name].value, first[name].value, atol=1e-12)
        np.testing.assert_allclose(vm[name].value, first[name].value, atol=1e-9)
        np.testing.assert_allclose(vm[name].std, first[name].std, rtol=1e-9)


def test_corrupt_cache_entry_is_rebuilt() -> None:
    fn = chain("vm").mapped_functions(((3, True, False),))["tool"].cost
    compile_functions([fn])
    library = LAST_BUILD.libraries[fn.name()]
    library.write_bytes(b"not a shared library")
    (loaded,) = compile_functions([fn])
    assert LAST_BUILD.compiled == [fn.name()]
    args = [np.ones(fn.size_in(i)) for i in range(fn.n_in())]
    assert float(loaded(*args)) == pytest.approx(float(fn(*args)), rel=1e-12)


def test_concurrent_builds_of_one_entry(tmp_path: Path) -> None:
    """Four processes asking for one entry at once: one compiles it, the three others wait for
    its lock and load its library (each prints what its build report says), and nothing but
    the library and its seal is left in the cache."""
    script = textwrap.dedent("""
        import sys, time, casadi as ca
        from pathlib import Path
        from casadi_calib.engine.native.codegen import LAST_BUILD, compile_functions
        x = ca.SX.sym("x", 3)
        f = ca.Function("concurrent_probe", [x], [ca.sin(x).T @ ca.exp(x)])
        cache, ready, go = map(Path, sys.argv[1:])
        ready.touch()
        while not go.exists():  # the four ask together
            time.sleep(0.001)
        (g,) = compile_functions([f], directory=cache)
        print(float(g([0.1, 0.2, 0.3])), len(LAST_BUILD.compiled),
              len(LAST_BUILD.loaded_from_cache))
    """)
    cache, go = tmp_path / "cache", tmp_path / "go"
    ready = [tmp_path / f"ready{i}" for i in range(4)]
    procs = [
        subprocess.Popen([sys.executable, "-c", script, str(cache), str(r), str(go)],
                         stdout=subprocess.PIPE, text=True)
        for r in ready
    ]
    deadline = time.monotonic() + 120
    while not all(r.exists() for r in ready) and time.monotonic() < deadline:
        time.sleep(0.005)
    go.touch()
    outputs = [p.communicate()[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    x = np.array([0.1, 0.2, 0.3])
    expected = float(np.sin(x) @ np.exp(x))  # by numpy
    assert all(float(value) == pytest.approx(expected, rel=1e-12) for value, _, _ in outputs)
    assert sorted((int(c), int(k)) for _, c, k in outputs) == [(0, 1)] * 3 + [(1, 0)]
    assert sorted(p.name.split("-")[0] + p.suffix for p in cache.iterdir()) == [
        "concurrent_probe.so", "concurrent_probe.sum"]  # no build folder nor lock left


def test_export_writes_code_library_and_description(tmp_path: Path) -> None:
    problem = chain("vm")
    written = problem.export(tmp_path / "out", counts=(5,))
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["libresiduals.so", "residuals.c", "residuals.h", "residuals.txt"], names
    text = (tmp_path / "out" / "residuals.txt").read_text()
    assert "tool_residual" in text and "tool_jacobian" in text and "T_ba.rz" in text
    assert "tool_gauss_newton_64" in text  # 5 samples padded to a chunk of one step, 64
    # the mapped functions' note says how their J^T J output is laid out
    assert "at V; J^T J is given as its upper triangle (the matrix is symmetric)" in text
    # Load in another process and compare with the virtual machine.
    rng = np.random.default_rng(2)
    x = 0.1 * rng.normal(size=12)
    nominal = np.concatenate([lie.se3_exp(rng.normal(size=6)).ravel(order="F") for _ in range(2)])
    d = chain_data(1, 3)[0]
    W = np.diag(1 / SIGMA)
    jac_vm = next(f for f, _ in problem.sample_functions() if f.name() == "tool_jacobian")
    expected = np.asarray(jac_vm(x, nominal, d, W))
    script = textwrap.dedent(f"""
        import casadi as ca, numpy as np, sys
        f = ca.external("tool_jacobian", {str(written["so"])!r})
        args = [np.array(a) for a in {[x.tolist(), nominal.tolist(), d.tolist(), W.tolist()]!r}]
        np.save(sys.argv[1], np.asarray(f(*args)))
    """)
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "J.npy")], check=True)
    np.testing.assert_allclose(np.load(tmp_path / "J.npy"), expected, rtol=1e-12, atol=1e-9)


def _probe(name: str) -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [ca.sin(x).T @ ca.exp(x)])


@pytest.mark.parametrize("damage", ["truncated", "flipped byte", "no checksum", "empty"])
def test_damaged_cache_entry_is_never_loaded_but_rebuilt(tmp_path: Path, damage: str) -> None:
    fn = _probe("damage_probe")
    compile_functions([fn], directory=tmp_path)
    library = LAST_BUILD.libraries[fn.name()]
    data = library.read_bytes()
    if damage == "truncated":  # loading it would be a SIGBUS
        library.write_bytes(data[: len(data) // 2])
    elif damage == "flipped byte":
        library.write_bytes(data[:1000] + bytes([data[1000] ^ 0xFF]) + data[1001:])
    elif damage == "no checksum":  # an entry of an older version, or a killed build's
        library.with_name(library.name + ".sum").unlink()
    else:
        library.write_bytes(b"")
    (loaded,) = compile_functions([fn], directory=tmp_path)
    assert LAST_BUILD.compiled == [fn.name()]
    assert float(loaded([0.1, 0.2, 0.3])) == pytest.approx(float(fn([0.1, 0.2, 0.3])), rel=1e-14)
    compile_functions([fn], directory=tmp_path)
    assert LAST_BUILD.loaded_from_cache == [fn.name()]


def test_a_cache_folder_that_is_a_file_falls_back_with_one_notice(tmp_path: Path) -> None:
    blocked = tmp_path / "cache"
    blocked.write_text("not a folder")
    fn = _probe("fallback_probe")
    with pytest.warns(RuntimeWarning, match=r"the compile cache .*cache cannot be written"):
        (loaded,) = compile_functions([fn], directory=blocked)
    assert float(loaded([0.1, 0.2, 0.3])) == pytest.approx(float(fn([0.1, 0.2, 0.3])))
    assert LAST_BUILD.libraries[fn.name()].parent == codegen._fallback_cache
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once; the fallback's entries are reused
        compile_functions([fn], directory=blocked)
    assert LAST_BUILD.loaded_from_cache == [fn.name()]


def test_folders_of_killed_builds_are_removed(tmp_path: Path) -> None:
    import os

    killed, live, recent = (tmp_path / f"build-{n}" for n in ("killed", "live", "recent"))
    for path in (killed, live, recent):
        path.mkdir()
        (path / "half.c").write_text("int x")
    for path in (killed, live):
        os.utime(path, (0, 0))
    fd = codegen._lock(live)  # a build still running in another process
    try:
        compile_functions([_probe("cleanup_probe")], directory=tmp_path)
    finally:
        os.close(fd)
    left = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert left == ["build-live", "build-recent"]


def test_a_full_cache_falls_back_to_a_private_one_with_a_notice(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A write under the cache failing with ENOSPC mid-build: the build is redone in this
    process's private cache, with one notice (it failed the solve); failing there too is
    one CompileError naming the cache."""
    import errno

    real_seal = codegen._seal

    def full_under_cache(library: Path, sealed: Path) -> None:
        if library.is_relative_to(tmp_path):
            raise OSError(errno.ENOSPC, "No space left on device")
        real_seal(library, sealed)

    monkeypatch.setattr(codegen, "_seal", full_under_cache)
    monkeypatch.setattr(codegen, "_fallback_cache", None)
    fn = _probe("full_probe")
    with pytest.warns(RuntimeWarning, match=r"the compile cache .* cannot be written \(No space "
                                            r"left on device\): compiling into "):
        (loaded,) = compile_functions([fn], directory=tmp_path / "cache")
    assert float(loaded([0.1, 0.2, 0.3])) == pytest.approx(float(fn([0.1, 0.2, 0.3])), rel=1e-14)
    assert LAST_BUILD.libraries[fn.name()].parent == codegen._fallback_cache
    assert not list((tmp_path / "cache").glob("build-*"))

    def full(*_: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(codegen, "_seal", full)
    with pytest.raises(CompileError, match=r"the compile cache .*: cannot build: No space left"):
        compile_functions([_probe("full_probe_2")], directory=tmp_path / "cache")
    assert not list((tmp_path / "cache").glob("build-*"))


def test_a_cache_entry_replaced_by_a_folder_is_rebuilt(tmp_path: Path) -> None:
    """A folder where a cached library was: rebuilt (every solve failed until it was removed
    by hand)."""
    fn = _probe("folder_probe")
    compile_functions([fn], directory=tmp_path)
    library = LAST_BUILD.libraries[fn.name()]
    library.unlink()
    library.mkdir()
    (library / "something").write_text("x")
    (loaded,) = compile_functions([fn], directory=tmp_path)
    assert LAST_BUILD.compiled == [fn.name()] and library.is_file()
    assert float(loaded([0.1, 0.2, 0.3])) == pytest.approx(float(fn([0.1, 0.2, 0.3])), rel=1e-14)


def test_export_without_a_compiler_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``export`` with no compiler: one CompileError naming CC, nothing on disk (it wrote the
    C code without the library, exit 0, with Python's raw RuntimeWarning)."""
    from casadi_calib import load_problem
    from casadi_calib.pipeline import export_problem

    monkeypatch.setenv("CC", "/nonexistent/cc")
    spec = load_problem(Path(__file__).resolve().parents[3] / "problems" / "force.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no notice besides the error
        with pytest.raises(CompileError, match=r"force.toml: cannot export libforce.so: "
                                               r"CC='/nonexistent/cc' is not a program"):
            export_problem(spec, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_warm_load_of_a_map_neither_maps_nor_generates_code(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A MapSpec's entry is found by the one-sample function's serialization: once compiled,
    loading it builds no map and generates no C, and the loaded library computes what the built
    map computes, with the signature the spec predicts without building it."""
    x, c, s = ca.SX.sym("x", 3), ca.SX.sym("c", 2, 2), ca.SX.sym("s", 2)
    one = ca.Function("warm_probe", [x, c, s], [ca.sin(x).T @ ca.exp(x) * s, ca.dot(c @ s, s)])
    spec = codegen.MapSpec(one, "warm_probe_4", 4, same=(1,), reduced=(1,))
    built = spec.build()
    assert codegen._signature(spec) == codegen._signature(built)
    compile_functions([spec], directory=tmp_path)
    assert LAST_BUILD.compiled == ["warm_probe_4"]

    def refused(*_: object) -> None:
        raise AssertionError("a warm load built the map or generated its code")

    monkeypatch.setattr(codegen.MapSpec, "build", refused)
    monkeypatch.setattr(codegen, "generate_c", refused)
    (loaded,) = compile_functions([spec], directory=tmp_path)
    assert LAST_BUILD.loaded_from_cache == ["warm_probe_4"] and LAST_BUILD.compiled == []
    rng = np.random.default_rng(3)
    args = [rng.normal(size=built.size_in(i)) for i in range(built.n_in())]
    for out_l, out_b in zip(loaded(*args), built(*args), strict=True):
        np.testing.assert_allclose(np.asarray(out_l), np.asarray(out_b), rtol=1e-14)
    # another map of the same function (other n or reduction) is another entry
    other = codegen.MapSpec(one, "warm_probe_4", 4, same=(1,), reduced=())
    monkeypatch.undo()
    compile_functions([other], directory=tmp_path)
    assert LAST_BUILD.compiled == ["warm_probe_4"]


def test_another_compiler_binary_is_another_cache_entry(tmp_path: Path) -> None:
    """The compiler's identity (resolved path, size, modification time) is in the key: the
    same compiler at another path, or changed in place, compiles anew."""
    real = codegen.find_compiler()
    assert real is not None
    wrapper = tmp_path / "bin" / "mycc"
    wrapper.parent.mkdir()
    wrapper.write_text(f'#!/bin/sh\nexec {real} "$@"\n')
    wrapper.chmod(0o755)
    fn = _probe("compiler_probe")
    compile_functions([fn], directory=tmp_path, compiler=real)
    compile_functions([fn], directory=tmp_path, compiler=str(wrapper))
    assert LAST_BUILD.compiled == [fn.name()]
    compile_functions([fn], directory=tmp_path, compiler=str(wrapper))
    assert LAST_BUILD.loaded_from_cache == [fn.name()]
    codegen._compiler_identity.cache_clear()  # a new process would see the change
    import os

    os.utime(wrapper, ns=(0, 10**9))
    compile_functions([fn], directory=tmp_path, compiler=str(wrapper))
    assert LAST_BUILD.compiled == [fn.name()]


def test_the_cost_map_is_built_only_when_asked_for() -> None:
    problem = chain("compiled")
    (mapped,) = problem.mapped_functions(((8, True, False),)).values()
    assert "cost" not in vars(mapped)  # not built for a Gauss-Newton solve
    args = [np.ones(mapped.cost.size_in(i)) for i in range(mapped.cost.n_in())]
    assert mapped.cost.class_name() != "External" and np.isfinite(float(mapped.cost(*args)))


def test_isa_flags_follow_the_cpu_and_key_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """-mavx2 -mfma only where /proc/cpuinfo lists avx2 and fma, in the key of every entry
    compiled with them (a library built with them is never loaded on a CPU without them)."""
    cached = codegen.isa_flags
    cached.cache_clear()
    try:
        cpu = Path("/proc/cpuinfo")
        if codegen.platform.machine().lower() in ("x86_64", "amd64") and cpu.exists():
            listed = {"avx2", "fma"} <= set(next(
                line for line in cpu.read_text().splitlines() if line.startswith("flags")
            ).partition(":")[2].split())
            assert codegen.isa_flags() == (codegen.ISA_FLAGS if listed else ())
        else:
            assert codegen.isa_flags() == ()
        fn = _probe("isa_probe")
        monkeypatch.setattr(codegen, "isa_flags", lambda: ("-mavx2", "-mfma"))
        compile_functions([fn], directory=tmp_path)
        with_isa = LAST_BUILD.libraries[fn.name()]
        monkeypatch.setattr(codegen, "isa_flags", lambda: ())
        compile_functions([fn], directory=tmp_path)
        assert LAST_BUILD.compiled == [fn.name()]  # another key, compiled anew
        assert LAST_BUILD.libraries[fn.name()] != with_isa
        assert codegen.flags_for("x" * (codegen.LARGE_SOURCE + 1)) == codegen.LARGE_FLAGS
    finally:
        cached.cache_clear()


def test_a_compiler_that_refuses_the_isa_flags_builds_without_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = codegen.find_compiler()
    assert real is not None
    wrapper = tmp_path / "bin" / "plaincc"
    wrapper.parent.mkdir()
    wrapper.write_text(
        '#!/bin/sh\nfor a in "$@"; do [ "$a" = -mfma ] && { echo "unknown -mfma" >&2; exit 1; }; '
        f'done\nexec {real} "$@"\n'
    )
    wrapper.chmod(0o755)
    monkeypatch.setattr(codegen, "isa_flags", lambda: codegen.ISA_FLAGS)
    fn = _probe("plain_probe")
    (loaded,) = compile_functions([fn], directory=tmp_path, compiler=str(wrapper))
    assert LAST_BUILD.compiled == [fn.name()]
    np.testing.assert_array_equal(np.asarray(loaded(2.0)), np.asarray(fn(2.0)))


def test_the_compiler_is_cc_gcc_or_clang_and_its_absence_says_what_to_do(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``$CC`` (its first word) when set, else the first of cc, gcc and clang on the PATH
    (a stand-in ``which`` here); without one, the reason says what to install or set."""
    monkeypatch.delenv("CC", raising=False)
    for installed, want in (({"gcc", "clang"}, "/bin/gcc"), ({"clang"}, "/bin/clang"),
                            ({"cc", "gcc"}, "/bin/cc")):
        monkeypatch.setattr(codegen.shutil, "which",
                            lambda n, found=installed: f"/bin/{n}" if n in found else None)
        assert codegen.find_compiler() == want
    monkeypatch.setattr(codegen.shutil, "which", lambda n: None)
    assert codegen.find_compiler() is None
    assert codegen.no_compiler_reason() == (
        "no C compiler found (install cc, gcc or clang, or set CC)")
    monkeypatch.setenv("CC", "mycc -O2")
    assert codegen.find_compiler() is None
    assert codegen.no_compiler_reason() == (
        "CC='mycc -O2' is not a program on the PATH (set CC to an installed C compiler, or "
        "unset it to use cc, gcc or clang)")
    monkeypatch.setattr(codegen.shutil, "which", lambda n: f"/opt/{n}")
    assert codegen.find_compiler() == "/opt/mycc"


def test_the_c_code_with_and_without_its_header() -> None:
    """From memory without a header (C++ guards added, header ""), through files with one
    (the header declares the function)."""
    source, header = codegen.generate_c(_probe("probe_c"))
    assert header == "" and "#ifdef __cplusplus" in source and "int probe_c(" in source
    source, header = codegen.generate_c(_probe("probe_h"), with_header=True)
    assert "int probe_h(" in source and "int probe_h(" in header
    assert "#ifdef __cplusplus" in header


def test_an_export_describes_its_functions_and_refuses_a_file(tmp_path: Path) -> None:
    """residuals.txt: where it comes from, how to call it, then each function's inputs and
    outputs (written out here by hand) with its note, a blank line between; a target that is
    a file is named in one line."""
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2, 2)
    f = ca.Function("f", [x], [ca.sumsqr(x)], ["q"], ["cost"])
    g = ca.Function("g", [x, y], [ca.vertcat(x, y[0, 0])], ["q", "W"], ["r"])
    written = codegen.export([f, g], tmp_path / "out", name="demo", notes={"g": "g's note"})
    assert sorted(written) == ["c", "h", "so", "txt"]
    assert written["txt"].read_text() == (
        f"Functions generated by casadi_calib (CasADi {ca.CasadiMeta.version()}).\n"
        "Call from Python: casadi.external(name, 'libdemo.so'); from C: include demo.h and "
        "link libdemo.so.\n\n"
        "f: 1 inputs, 1 outputs\n"
        "  in  0: q 3x1 (dense, column-major)\n"
        "  out 0: cost 1x1 (dense, column-major)\n\n"
        "g: 2 inputs, 1 outputs\n"
        "  in  0: q 3x1 (dense, column-major)\n"
        "  in  1: W 2x2 (dense, column-major)\n"
        "  out 0: r 4x1 (dense, column-major)\n"
        "  g's note\n")
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match=r"^cannot write into .*file: it is a file, "
                                                 r"not a folder$"):
        codegen.export([f], tmp_path / "file")
