"""The Section VII-A kernel's native code (``world.sim.kernel``): compiled by numba once per
machine (in a child process), kept, and loaded into every process with llvmlite's MCJIT, without
numba (how and why: docs/REPRODUCTION.md).  The object calls libm and the Python C API, resolved
in this process, and numba's runtime only on paths the kernel never takes (``_RUNTIME``), defined
here as traps; a kernel that needed more runs as numba's own function.  ``NUMBA_DISABLE_JIT=1``:
the kernel's Python source runs instead.
"""

import atexit
import ctypes
import hashlib
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

# numba's runtime helpers, called only from the C wrapper's report of an exception (nothing in
# the kernel raises) and an array's destructor (no array of the kernel owns memory)
_RUNTIME = ("numba_", "NRT_")
_RUNTIME_CALLERS = ("cfunc.", "NRT_decref")
_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
_ARGTYPES = (_i64, _i64, _ptr, _ptr, _f64, _f64, _i64, _f64, _f64, _i64, _ptr, _ptr, _i64)
_PROTOTYPE = ctypes.CFUNCTYPE(_i64, *_ARGTYPES, _ptr, _ptr, _ptr)

# the compile child prints the object; it blocks numba's probes for optional features (BLAS
# through SciPy for np.dot, and cffi), much of the time numba takes to ready its compiler
_CHILD = "from world.sim.native import compile_child; compile_child()"
_PROBES = ("scipy.linalg.cython_blas", "cffi")
_UNKEPT = 3  # the child's exit status when the object would need more than this module has
_ROOT = Path(__file__).resolve().parents[2]  # the folder holding the ``world`` package

_kernel: Callable[..., int] | None = None
_keep: list[Any] = []  # the MCJIT engine that owns the kernel's code
_child: subprocess.Popen[bytes] | None = None  # compiling the kernel
origin = ""
"""How this process got the kernel: "kept", "compiled" (by the child or here, then kept),
"numba" (numba's own function), "interpreted" (``NUMBA_DISABLE_JIT=1``); "" before."""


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
    return llvm.Target.from_triple(triple).create_target_machine(
        cpu=cpu, features=features, opt=3, reloc=reloc, codemodel="jitdefault", jit=True
    )


def cache_key(llvm: Any) -> str:
    """The kernel's source, numba's and llvmlite's versions, Python and the CPU, hashed."""
    import importlib.util

    import llvmlite

    h = hashlib.sha256()
    for name in ("kernel.py", "layout.py", "fast.py", "native.py"):
        h.update((Path(__file__).parent / name).read_bytes())
    spec = importlib.util.find_spec("numba")
    if spec is not None and spec.origin is not None:
        version = Path(spec.origin).with_name("_version.py")
        h.update(version.read_bytes() if version.exists() else spec.origin.encode())
    triple, cpu, features = _host(llvm)
    h.update(f"{llvmlite.__version__}|{sys.version}|{triple}|{cpu}|{features}".encode())
    return h.hexdigest()[:24]


def _callee(line: str) -> str:
    """The function a ``declare`` or ``call`` line of LLVM IR names."""
    return line.split("@", 1)[1].split("(", 1)[0].strip('"')


def _externals(ir: str) -> list[str]:
    """The functions the module declares but does not define (LLVM intrinsics left out)."""
    declared = (_callee(line) for line in ir.splitlines() if line.startswith("declare "))
    return [name for name in declared if not name.startswith("llvm.")]


def _runtime_unreached(ir: str) -> bool:
    """Whether every call of a numba runtime helper is on the wrapper's exception path or in
    the reference counting (see ``_RUNTIME``)."""
    caller = ""
    for line in ir.splitlines():
        if line.startswith("define "):
            caller = line.split("@", 1)[1].lstrip('"')
        elif " call " in line and "@" in line:
            callee = _callee(line)
            helper = callee.startswith(_RUNTIME) and callee not in ("NRT_incref", "NRT_decref")
            if helper and not caller.startswith(_RUNTIME_CALLERS):
                return False
    return True


def _resolvable(name: str) -> bool:
    """A runtime helper (a trap), or a symbol of the process: the Python C API and libm."""
    return name.startswith(_RUNTIME) or hasattr(ctypes.pythonapi, name)


def _build(llvm: Any) -> tuple[dict[str, Any], bytes] | Callable[..., int]:
    """Compile the kernel with numba: its object and header, or numba's callable when the
    object would need a function this module cannot provide."""
    from world.sim.kernel import KERNEL

    ir = KERNEL.inspect_llvm()
    externals = _externals(ir)
    if not (_runtime_unreached(ir) and all(_resolvable(n) for n in externals)):
        return KERNEL.ctypes  # type: ignore[no-any-return]
    obj = _object(llvm, KERNEL, ir)
    header = {"symbol": KERNEL.native_name, "externals": externals, "sha256": _digest(obj)}
    return header, obj


def _object(llvm: Any, compiled: Any, ir: str) -> bytes:
    """The object code numba's JIT made of the kernel's module ``ir`` (numba keeps it for its
    own cache); made again from ``ir`` if this numba keeps none."""
    try:
        return compiled._library.serialize_using_object_code()[2][0]  # type: ignore[no-any-return]
    except (AttributeError, IndexError, RuntimeError, TypeError, ValueError):
        from numba.core.codegen import get_host_cpu_features

        tm = _target_machine(llvm, get_host_cpu_features())
        return tm.emit_object(llvm.parse_assembly(ir))  # type: ignore[no-any-return]


def _load(llvm: Any, header: dict[str, Any], obj: bytes) -> Callable[..., int]:
    externals = header["externals"]
    missing = [n for n in externals if not _resolvable(n)]
    if missing:
        raise RuntimeError(f"kernel object: unresolvable functions {missing}")
    ir = ["declare void @llvm.trap()"]  # the runtime helpers as traps, the rest of this process
    for name in externals:
        if name.startswith(_RUNTIME):
            ir.append(f'define void @"{name}"() {{\n  call void @llvm.trap()\n  unreachable\n}}')
        else:
            llvm.add_symbol(name, ctypes.cast(getattr(ctypes.pythonapi, name), _ptr).value)
    tm = _target_machine(llvm, _host(llvm)[2])
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly("\n".join(ir)), tm)
    engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    address = engine.get_function_address(header["symbol"])
    if not address:
        raise RuntimeError(f"kernel object: no symbol {header['symbol']!r}")
    _keep.append(engine)
    return _PROTOTYPE(address)  # type: ignore[no-any-return]


def _digest(obj: bytes) -> str:
    return hashlib.sha256(obj).hexdigest()


def _pack(header: dict[str, Any], obj: bytes) -> bytes:
    return json.dumps(header).encode() + b"\n" + obj


def _read(path: Path) -> tuple[dict[str, Any], bytes] | None:
    """A kept object and its header; None when missing, unreadable or not what was written."""
    try:
        return _unpack(path.read_bytes())
    except OSError:
        return None


def _unpack(data: bytes) -> tuple[dict[str, Any], bytes] | None:
    """A header line and the object after it; None when it is not what ``_pack`` made."""
    head, _, obj = data.partition(b"\n")
    try:
        header = json.loads(head)
    except ValueError:
        return None
    if not isinstance(header, dict) or header.get("sha256") != _digest(obj):
        return None
    typed = isinstance(header.get("symbol"), str) and isinstance(header.get("externals"), list)
    return (header, obj) if typed else None


def _write(dirs: list[Path], name: str, header: dict[str, Any], obj: bytes) -> None:
    """Keep the object in the first folder that takes it (atomically: write, then rename)."""
    for folder in dirs:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f"{name}.{os.getpid()}.tmp"
            tmp.write_bytes(_pack(header, obj))
            os.replace(tmp, folder / name)
            return
        except OSError:
            continue


def _interpreted() -> Callable[..., int]:
    """The kernel's Python source, run by the interpreter (``NUMBA_DISABLE_JIT=1``)."""
    from world.sim.kernel import KERNEL

    pointers = [i for i, kind in enumerate(_PROTOTYPE._argtypes_) if kind is _ptr]
    as_array = ctypes.POINTER(ctypes.c_double)

    def call(*args: Any) -> int:
        a = [ctypes.cast(v, as_array) if i in pointers else v for i, v in enumerate(args)]
        return int(KERNEL(*a))

    return call


def _interpreting() -> bool:
    return os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


def _name(llvm: Any) -> str:
    return f"kernel-{cache_key(llvm)}.o"


def start() -> None:
    """On a fresh install (no kernel object in any cache folder), start compiling the kernel in
    a child process; else nothing.  It imports nothing, so a command can call it first."""
    global _child
    if _kernel is not None or _child is not None or _interpreting():
        return
    if not any(next(d.glob("kernel-*.o"), None) for d in cache_dirs()):
        _child = _spawn()


def prepare() -> None:
    """Load the kept kernel, or start compiling it in a child process (``kernel`` waits for it)."""
    global _kernel, _child, origin
    start()
    if _kernel is not None or _child is not None:
        return
    if _interpreting():
        _kernel, origin = _interpreted(), "interpreted"
        return
    import llvmlite.binding as llvm

    name = _name(llvm)
    for kept in (k for k in (_read(d / name) for d in cache_dirs()) if k is not None):
        try:
            _kernel, origin = _load(llvm, *kept), "kept"
            return
        except RuntimeError:
            continue
    _child = _spawn()


def _spawn() -> subprocess.Popen[bytes] | None:
    """The compile child, importing this ``world`` package; stopped at exit if not waited for."""
    path = os.pathsep.join([str(_ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    argv = [sys.executable, "-c", _CHILD]
    try:
        proc = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    except OSError:  # no interpreter to start: ``kernel`` compiles in this process
        return None
    atexit.register(_abandon, proc)
    return proc


def _abandon(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def compile_child() -> None:
    """The compile child: the kernel's header and object on stdout, or exit status ``_UNKEPT``."""
    for probe in _PROBES:
        sys.modules[probe] = None  # type: ignore[assignment]  # importing it: ImportError, "absent"
    import llvmlite.binding as llvm

    built = _build(llvm)
    if callable(built):
        raise SystemExit(_UNKEPT)
    sys.stdout.buffer.write(_pack(*built))
    sys.stdout.flush()
    os._exit(0)  # the parent reads to the pipe's end: not after tearing numba down


def _compiled() -> Callable[..., int]:
    """The child's object, kept and loaded; numba in this process when the child is missing or
    gave no object (it would need more than this module has, or it failed: the error shows here)."""
    global _child, origin
    import llvmlite.binding as llvm  # while the child compiles

    built = None
    if _child is not None:
        out, _ = _child.communicate()
        built = _unpack(out) if _child.returncode == 0 else None
        _child = None
    if built is None:
        from_numba = _build(llvm)
        if callable(from_numba):
            origin = "numba"
            return from_numba
        built = from_numba
    _write(cache_dirs(), _name(llvm), *built)
    origin = "compiled"
    return _load(llvm, *built)


def kernel() -> Callable[..., int]:
    """The native kernel (``world.sim.kernel.SIGNATURE``), loaded or compiled once."""
    global _kernel
    prepare()
    if _kernel is None:
        _kernel = _compiled()
    return _kernel
