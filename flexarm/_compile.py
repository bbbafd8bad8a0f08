"""Loads the compiled kernels for an N: the built-in extension, or one derived and compiled on first use."""

import contextlib
import fcntl
import hashlib
import importlib.machinery
import importlib.util
import os
from pathlib import Path
import shutil
import sys
import tempfile

REPO = Path(__file__).resolve().parent.parent
_loaded = {}


def cache_root():
    """Per-user cache folder: $XDG_CACHE_HOME/flexarm, else ~/.cache/flexarm."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "flexarm"


def _builtin():
    try:
        from . import _flexarm
    except ImportError as exc:  # pragma: no cover - only without a build
        raise ImportError("the compiled extension flexarm._flexarm is missing: install with "
                          "`pip install -e .` (or `make install`)") from exc
    return _flexarm


def _load_build_module():
    path = REPO / "build.py"
    if not path.exists():
        raise RuntimeError("building kernels for a new N needs the flexarm source tree (build.py, csrc/, "
                           "derive/); install flexarm from a source checkout with `pip install -e .`")
    spec = importlib.util.spec_from_file_location("_flexarm_build", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _key(N, build):
    h = hashlib.sha256()
    for folder, pattern in ((REPO / "derive", "*.py"), (REPO / "csrc", "*")):
        for p in sorted(folder.glob(pattern)):
            if p.is_file():
                h.update(p.name.encode())
                h.update(p.read_bytes())
    h.update((REPO / "build.py").read_bytes())
    import sympy
    h.update(f"N={N};flags={build.compile_flags()};py={sys.version_info[:2]};sympy={sympy.__version__};"
             f"abi={importlib.machinery.EXTENSION_SUFFIXES[0]}".encode())
    return h.hexdigest()[:16]


@contextlib.contextmanager
def _locked(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _import_from(folder, module_name):
    for p in Path(folder).iterdir():
        if p.name.startswith(module_name + ".") and p.suffix in (".so", ".pyd"):
            spec = importlib.util.spec_from_file_location(module_name, p)
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            return mod
    return None


def build_on_demand(N, log=None):
    """Derive, emit and compile the kernels for N into the cache (once; safe across processes)."""
    build = _load_build_module()
    key = _key(N, build)
    name = f"_flexarm_n{N}_{key}"
    root = cache_root()
    final = root / f"n{N}-{key}"
    if final.is_dir():
        mod = _import_from(final, name)
        if mod is not None:
            return mod
    with _locked(root / f"n{N}-{key}.lock"):
        if final.is_dir():
            mod = _import_from(final, name)
            if mod is not None:
                return mod
            shutil.rmtree(final)
        if str(REPO) not in sys.path:
            sys.path.insert(0, str(REPO))
        from derive.write import write_model
        work = Path(tempfile.mkdtemp(prefix=f"n{N}-", dir=root))
        try:
            (log or (lambda m: None))(f"flexarm: deriving and compiling kernels for N={N} into {final}")
            write_model(N, work / "generated", log=log)
            ffi = build.make_builder(name, gen_dir=work / "generated", Ns=[N])
            ffi.compile(tmpdir=str(work / "build"), verbose=False)
            (work / "build").rename(final)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        mod = _import_from(final, name)
        if mod is None:
            raise RuntimeError(f"compiled module {name} not found in {final}")
        return mod


def load(N, log=None):
    """(ffi, lib) whose lib.flexarm_model_get(N) is not NULL."""
    if N in _loaded:
        return _loaded[N]
    mod = _builtin()
    if mod.lib.flexarm_model_get(N) == mod.ffi.NULL:
        mod = build_on_demand(N, log=log)
    _loaded[N] = (mod.ffi, mod.lib)
    return _loaded[N]


def builtin_ns():
    """N compiled into the built-in extension."""
    mod = _builtin()
    return [N for N in range(1, 257) if mod.lib.flexarm_model_get(N) != mod.ffi.NULL]


STATUS = {0: "ok", -1: "bad argument", -2: "mass matrix not positive definite", -3: "non-finite value",
          -4: "out of memory", -5: "plant and controller do not fit together", -6: "system call failed",
          -7: "interrupted"}


class KernelError(RuntimeError):
    """A compiled kernel returned a non-OK status."""

    def __init__(self, where, status):
        self.status = status
        super().__init__(f"{where} failed: {STATUS.get(status, 'unknown status')} (status {status})")


def check(where, status):
    """Raise KernelError unless status is 0."""
    if status != 0:
        raise KernelError(where, status)
