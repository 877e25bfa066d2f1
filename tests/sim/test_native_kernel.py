"""The native kernel: a fresh install compiles it in a child process and keeps it; its kept
object loads without numba and gives the compiled results bit for bit; the interpreted source
gives them too; a kept object that is not what was written is not loaded; the checks on the
compiled module's external functions."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from world.sim import fast, native
from world.sim.experiment import Batch, circle_log, initial_angles, kernel_args, params_for

# a child process: whether ``start`` started the compile child and what it had imported, the
# table's stats and a log of both rules, whether numba was imported, how the kernel was had;
# argv[1], when given, replaces the compile child's code
_CHILD = """
import json, sys
from world.sim import native
if len(sys.argv) > 1:
    native._CHILD = sys.argv[1]
native.start()
early = [native._child is not None] + [m for m in ("numpy", "llvmlite") if m in sys.modules]
import numpy as np
from world.sim.experiment import Batch, circle_log, initial_angles, kernel_args, params_for
from world.sim import fast
out = {}
for rule in "AB":
    b = Batch(params_for(rule, 5), tuple(range(6)), 25.0, first_accesses="at_once")
    th = np.array([initial_angles(s, 5) for s in b.seeds])
    out[rule] = fast.run_many(*kernel_args(b, th)).tolist()
    out[rule + "log"] = circle_log(b, 3)[1].tolist()
print(json.dumps({
    "early": early, "runs": out, "numba": "numba" in sys.modules, "origin": native.origin
}))
"""


def _here() -> dict[str, list]:
    out = {}
    for rule in "AB":
        b = Batch(params_for(rule, 5), tuple(range(6)), 25.0, first_accesses="at_once")
        th = np.array([initial_angles(s, 5) for s in b.seeds])
        out[rule] = fast.run_many(*kernel_args(b, th)).tolist()
        out[rule + "log"] = circle_log(b, 3)[1].tolist()
    return out


def _child(*argv: str, **env: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, *argv],
        env={**os.environ, **env},
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(done.stdout)


def _same(a: dict[str, list], b: dict[str, list]) -> bool:
    return all(
        np.array_equal(np.array(a[k]), np.array(b[k]), equal_nan=True) for k in ("A", "B", "Alog")
    ) and np.array_equal(np.array(a["Blog"]), np.array(b["Blog"]))


def test_a_fresh_cache_is_filled_once_then_loaded_without_numba(tmp_path):
    here = _here()
    first = _child(NUMBA_CACHE_DIR=str(tmp_path))  # a fresh install: numba compiles, in a child
    assert first["early"] == [True]  # started at once, importing neither NumPy nor llvmlite
    assert (first["origin"], first["numba"]) == ("compiled", False)
    assert [p.suffix for p in tmp_path.iterdir()] == [".o"]
    again = _child(NUMBA_CACHE_DIR=str(tmp_path))
    assert again["early"] == [False]
    assert (again["origin"], again["numba"]) == ("kept", False)
    assert _same(first["runs"], here) and _same(again["runs"], here)


def test_a_compile_child_that_fails_leaves_the_compilation_to_this_process(tmp_path):
    done = _child("raise SystemExit(1)", NUMBA_CACHE_DIR=str(tmp_path))
    assert (done["origin"], done["numba"]) == ("compiled", True)
    assert [p.suffix for p in tmp_path.iterdir()] == [".o"]
    assert _same(done["runs"], _here())


def test_the_interpreted_source_gives_the_compiled_results():
    child = _child(NUMBA_DISABLE_JIT="1")
    assert _same(child["runs"], _here())


def test_a_kept_object_that_is_not_what_was_written_is_not_loaded(tmp_path):
    obj = b"\x7fELF not really"
    header = {"symbol": "k", "externals": ["exp"], "sha256": native._digest(obj)}
    good = tmp_path / "good.o"
    good.write_bytes(json.dumps(header).encode() + b"\n" + obj)
    assert native._read(good) == (header, obj)
    bad = tmp_path / "bad.o"
    bad.write_bytes(json.dumps(header).encode() + b"\n" + obj[:-1])  # cut short
    assert native._read(bad) is None
    (tmp_path / "junk.o").write_bytes(b"not json\n")
    assert native._read(tmp_path / "junk.o") is None
    assert native._read(tmp_path / "missing.o") is None


_WRAPPER = 'define i64 @"cfunc.k"(i64 %a) {\n  call void @numba_gil_ensure(ptr %p)\n}\n'
_INNER = "define i32 @inner(ptr %r) {\n  call void @numba_do_raise(ptr %r)\n}\n"
_DECLS = "declare void @numba_gil_ensure(ptr)\ndeclare double @llvm.exp.f64(double)\n"


@pytest.mark.parametrize(
    ("ir", "unreached"),
    [
        (_WRAPPER + _DECLS, True),  # the C wrapper's exception report
        (_INNER + _WRAPPER + _DECLS, False),  # kernel code that raises
        (
            "define void @NRT_decref(ptr %m) {\n  call void @NRT_MemInfo_call_dtor(ptr %m)\n}\n",
            True,
        ),
        ("define i32 @f(ptr %m) {\n  call void @NRT_decref(ptr %m)\n}\n", True),  # refcount only
    ],
)
def test_numba_runtime_only_on_paths_the_kernel_never_takes(ir, unreached):
    assert native._runtime_unreached(ir) is unreached


def test_external_functions_leave_out_intrinsics_and_resolve_in_this_process():
    names = native._externals(_DECLS + "declare double @expm1(double) local_unnamed_addr #1\n")
    assert names == ["numba_gil_ensure", "expm1"]
    assert all(native._resolvable(n) for n in [*names, "PyErr_Clear", "exp"])
    assert not native._resolvable("no_such_function_anywhere")


def test_bad_shapes_are_named():
    b = Batch(params_for("B", 5), (0, 1), 5.0)
    th = np.array([initial_angles(s, 5) for s in b.seeds])
    args = list(kernel_args(b, th))
    with pytest.raises(ValueError, match="om0s: shape"):
        fast.run_many(th, args[1][:, :4], *args[2:])
    with pytest.raises(ValueError, match="thetas: 1 dimensions"):
        fast.run_many(th[0], *args[1:])
    with pytest.raises(ValueError, match=r"ka, gamma: shapes"):
        fast.run_many(*args[:8], args[8][:6], args[9])


def test_an_object_made_from_the_ir_when_numba_keeps_none_loads():
    import llvmlite.binding as llvm

    ir = 'define i64 @"k"(i64 %a) {\n  ret i64 %a\n}\n'
    obj = native._object(llvm, object(), ir)  # no library to take numba's object from
    header = {"symbol": "k", "externals": [], "sha256": native._digest(obj)}
    assert callable(native._load(llvm, header, obj))
