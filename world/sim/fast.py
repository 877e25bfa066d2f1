"""The compiled engine for Section VII-A: ``run_circle``, ``accesses`` and ``run_many`` call one
native kernel (its source and what it models: ``world.sim.kernel``).

numba compiles the kernel once per machine into object code, kept in a cache folder
(``NUMBA_CACHE_DIR``, else ``__pycache__`` beside this file, else ``~/.cache/circumnav``) under
a key of the kernel's source, numba's and llvmlite's versions, Python and the CPU.  Every
process, the compiling one included, loads that object with llvmlite's MCJIT and calls it
through ctypes, so a process that finds it never imports numba (importing numba and readying
its compiler costs more than the 200-run table).  The object calls libm and the Python C API,
resolved in this process, and numba's runtime only on paths the kernel never takes
(``_RUNTIME``), defined here as traps.  A kernel that needed more would run as numba's own
compiled function, keeping nothing.  With ``NUMBA_DISABLE_JIT=1`` the kernel's Python source
runs instead.
"""

import ctypes
import hashlib
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

TWO_PI = 2.0 * math.pi
RULE_A, RULE_B, RULE_C = 0, 1, 2
STATS = 11
"""Entries of a run's stats: t_c, accesses before t_c, after, measurements, dwell binds,
shortest interval, events, final max |β_i - 2πm/N|, final winding m, initial winding, waves."""
LOG_COLUMNS = 4
"""An access in the log: t, agent (1-based), β̂, τ_next."""
WORK_PER_AGENT, WORK_EXTRA = 13, 3
"""Float64 scratch of a run of N agents: WORK_PER_AGENT N + WORK_EXTRA."""

# numba's runtime helpers appear only on paths the kernel never takes: the C wrapper's report of
# an exception (nothing in the kernel raises) and an array's destructor (no array of the kernel
# owns memory); the object gets them as traps
_RUNTIME = ("numba_", "NRT_")
_RUNTIME_CALLERS = ("cfunc.", "NRT_decref")
_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
_ARGTYPES = (_i64, _i64, _ptr, _ptr, _f64, _f64, _i64, _f64, _f64, _i64, _ptr, _ptr, _i64)
_PROTOTYPE = ctypes.CFUNCTYPE(_i64, *_ARGTYPES, _ptr, _ptr, _ptr)

_kernel: Callable[..., int] | None = None
_keep: list[Any] = []  # the MCJIT engine that owns the kernel's code


def cache_dirs() -> list[Path]:
    """Where the kernel's object may be kept, in order of preference."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return [Path(os.environ["NUMBA_CACHE_DIR"])]
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return [Path(__file__).parent / "__pycache__", home / "circumnav"]


def _host(llvm: Any) -> tuple[str, str, str]:
    """The process's target triple, CPU name and CPU features."""
    features = llvm.get_host_cpu_features().flatten()
    return llvm.get_process_triple(), llvm.get_host_cpu_name(), features


def _target_machine(llvm: Any, features: str) -> Any:
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    triple, cpu, _ = _host(llvm)
    reloc = "static" if triple.startswith(("x86", "i686")) else "default"  # as numba's JIT
    target = llvm.Target.from_triple(triple)
    return target.create_target_machine(
        cpu=cpu, features=features, opt=3, reloc=reloc, codemodel="jitdefault", jit=True
    )


def cache_key(llvm: Any) -> str:
    """The kernel's source, numba's and llvmlite's versions, Python and the CPU, hashed."""
    import importlib.util

    h = hashlib.sha256()
    here = Path(__file__).parent
    for path in (here / "kernel.py", here / "fast.py"):
        h.update(path.read_bytes())
    spec = importlib.util.find_spec("numba")
    if spec is not None and spec.origin is not None:
        version = Path(spec.origin).with_name("_version.py")
        h.update(version.read_bytes() if version.exists() else spec.origin.encode())
    import llvmlite

    triple, cpu, features = _host(llvm)
    h.update(f"{llvmlite.__version__}|{sys.version}|{triple}|{cpu}|{features}".encode())
    return h.hexdigest()[:24]


def _externals(ir: str) -> list[str]:
    """The functions the module declares but does not define (LLVM intrinsics left out)."""
    names = []
    for line in ir.splitlines():
        if line.startswith("declare "):
            name = line.split("@", 1)[1].split("(", 1)[0].strip('"')
            if not name.startswith("llvm."):
                names.append(name)
    return names


def _runtime_unreached(ir: str) -> bool:
    """Whether every call of a numba runtime helper is on the wrapper's exception path or in
    the reference counting (see ``_RUNTIME``)."""
    caller = ""
    for line in ir.splitlines():
        if line.startswith("define "):
            caller = line.split("@", 1)[1].lstrip('"')
        elif " call " in line and "@" in line:
            callee = line.split("@", 1)[1].split("(", 1)[0].strip('"')
            helper = callee.startswith(_RUNTIME) and callee not in ("NRT_incref", "NRT_decref")
            if helper and not caller.startswith(_RUNTIME_CALLERS):
                return False
    return True


def _stubs(externals: list[str]) -> str:
    """LLVM IR defining the runtime helpers among ``externals`` as traps."""
    out = ["declare void @llvm.trap()"]
    for name in externals:
        if name.startswith(_RUNTIME):
            out.append(f'define void @"{name}"() {{\n  call void @llvm.trap()\n  unreachable\n}}')
    return "\n".join(out)


def _resolvable(name: str) -> bool:
    """A runtime helper (a trap), or a symbol of the process: the Python C API and libm."""
    return name.startswith(_RUNTIME) or hasattr(ctypes.pythonapi, name)


def _build(llvm: Any) -> tuple[dict[str, Any], bytes] | Callable[..., int]:
    """Compile the kernel with numba: its object and header, or numba's callable when the
    object would need a function this module cannot provide."""
    from numba.core.codegen import get_host_cpu_features

    from world.sim.kernel import KERNEL

    ir = KERNEL.inspect_llvm()
    externals = _externals(ir)
    if not (_runtime_unreached(ir) and all(_resolvable(n) for n in externals)):
        return KERNEL.ctypes  # type: ignore[no-any-return]
    tm = _target_machine(llvm, get_host_cpu_features())
    obj = tm.emit_object(llvm.parse_assembly(ir))
    header = {"symbol": KERNEL.native_name, "externals": externals, "sha256": _digest(obj)}
    return header, obj


def _load(llvm: Any, header: dict[str, Any], obj: bytes) -> Callable[..., int]:
    externals = header["externals"]
    missing = [n for n in externals if not _resolvable(n)]
    if missing:
        raise RuntimeError(f"kernel object: unresolvable functions {missing}")
    for name in externals:
        if not name.startswith(_RUNTIME):
            llvm.add_symbol(name, ctypes.cast(getattr(ctypes.pythonapi, name), _ptr).value)
    tm = _target_machine(llvm, _host(llvm)[2])
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly(_stubs(externals)), tm)
    engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    address = engine.get_function_address(header["symbol"])
    if not address:
        raise RuntimeError(f"kernel object: no symbol {header['symbol']!r}")
    _keep.append(engine)
    return _PROTOTYPE(address)  # type: ignore[no-any-return]


def _digest(obj: bytes) -> str:
    return hashlib.sha256(obj).hexdigest()


def _read(path: Path) -> tuple[dict[str, Any], bytes] | None:
    """A kept object and its header; None when missing, unreadable or not what was written."""
    try:
        head, _, obj = path.read_bytes().partition(b"\n")
        header = json.loads(head)
    except (OSError, ValueError):
        return None
    if not isinstance(header, dict) or header.get("sha256") != _digest(obj):
        return None
    if not isinstance(header.get("symbol"), str) or not isinstance(header.get("externals"), list):
        return None
    return header, obj


def _write(dirs: list[Path], name: str, header: dict[str, Any], obj: bytes) -> None:
    """Keep the object in the first folder that takes it (atomically: write, then rename)."""
    for folder in dirs:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f"{name}.{os.getpid()}.tmp"
            tmp.write_bytes(json.dumps(header).encode() + b"\n" + obj)
            os.replace(tmp, folder / name)
            return
        except OSError:
            continue


def _interpreted() -> Callable[..., int]:
    """The kernel's Python source, run by the interpreter (``NUMBA_DISABLE_JIT=1``)."""
    from world.sim.kernel import KERNEL

    pointers = (2, 3, 10, 11, 13, 14, 15)  # the float64 * arguments of SIGNATURE
    as_array = ctypes.POINTER(ctypes.c_double)

    def call(*args: Any) -> int:
        a = [ctypes.cast(v, as_array) if i in pointers else v for i, v in enumerate(args)]
        return int(KERNEL(*a))

    return call


def kernel() -> Callable[..., int]:
    """The native kernel (``world.sim.kernel.SIGNATURE``), loaded or compiled once."""
    global _kernel
    if _kernel is None and os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        _kernel = _interpreted()
    if _kernel is None:
        import llvmlite.binding as llvm

        dirs, name = cache_dirs(), f"kernel-{cache_key(llvm)}.o"
        kept = next((k for k in (_read(d / name) for d in dirs) if k is not None), None)
        if kept is not None:
            try:
                _kernel = _load(llvm, *kept)
            except RuntimeError:
                kept = None
        if kept is None:
            built = _build(llvm)
            if callable(built):
                _kernel = built
            else:
                _write(dirs, name, *built)
                _kernel = _load(llvm, *built)
    return _kernel


def _c(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _call(thetas, om0s, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log):  # type: ignore[no-untyped-def]
    th, om = _c(thetas), _c(om0s)
    runs, n = th.shape if th.ndim == 2 else (1, th.shape[0])
    if om.shape != th.shape:
        raise ValueError(f"om0s: shape {om.shape}, expected the shape of thetas {th.shape}")
    ka, gamma = _c(ka), _c(gamma)
    if ka.shape != (7,) or gamma.shape != (n,):
        raise ValueError(f"ka, gamma: shapes {ka.shape}, {gamma.shape}, expected (7,), ({n},)")
    work, stats = np.empty(WORK_PER_AGENT * n + WORK_EXTRA), np.empty((runs, STATS))
    scalars = (float(kappa), float(alpha), int(rule), float(horizon), float(min_dwell))
    logged = kernel()(
        runs, n, th.ctypes.data, om.ctypes.data, *scalars, int(bool(at_once)),
        ka.ctypes.data, gamma.ctypes.data, log.shape[0], log.ctypes.data,
        work.ctypes.data, stats.ctypes.data,
    )  # fmt: skip
    return stats, logged


def run_circle(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log_cap):  # type: ignore[no-untyped-def]
    """One run from the t = 0 snapshot whose rows carry ω = ``om0`` (``at_once``: every first
    access reads it, else each reads the uploads before it).  Returns stats[STATS] and the first
    ``log_cap`` accesses as (t, agent, beta_hat, tau_next), NaN past the last."""
    log = np.full((log_cap, LOG_COLUMNS), math.nan)
    stats, _ = _call(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log)
    return stats[0], log


def accesses(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log_cap):  # type: ignore[no-untyped-def]
    """As ``run_circle``, with only the logged accesses (at most ``log_cap``)."""
    log = np.empty((log_cap, LOG_COLUMNS))
    stats, k = _call(theta0, om0, kappa, alpha, rule, horizon, min_dwell, at_once, ka, gamma, log)
    return stats[0], log[: min(k, log_cap)]


def run_many(thetas, om0s, *args):  # type: ignore[no-untyped-def]
    """stats[r, STATS] of the runs from ``thetas[r]`` with snapshot ω ``om0s[r]``; ``args``
    as for ``run_circle``, without ``log_cap``."""
    th = _c(thetas)
    if th.ndim != 2:
        raise ValueError(f"thetas: {th.ndim} dimensions, expected 2 (runs x N)")
    return _call(th, om0s, *args, np.empty((0, LOG_COLUMNS)))[0]
