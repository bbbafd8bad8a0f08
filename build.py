"""cffi builder (out-of-line API mode): compiles the C runtime in csrc/ and the generated kernels into one module.

`pip install .` builds ``flexarm._flexarm`` with every N found in generated/; ``flexarm.Arm(N=...)`` for any
other N calls :func:`make_builder` on a freshly derived folder (see flexarm/_compile.py).

Compiler flags: ``-O3 -fno-tree-vectorize`` (see csrc/kernels.h) plus ``FLEXARM_ARCH_FLAGS`` (default ``-march=native``; set it to an empty string or,
e.g., ``-march=x86-64-v2`` for a portable build).
"""

import os
from pathlib import Path
import re

from cffi import FFI

ROOT = Path(__file__).resolve().parent
CSRC = ROOT / "csrc"
GENERATED = ROOT / "generated"
RUNTIME_SOURCES = ("model.c", "sim.c", "bench.c", "rt.c")
CDEF_FILES = ("flexarm_cdef.h", "bench_cdef.h", "rt_cdef.h")


def compile_flags():
    """-O3 and the architecture flags (env FLEXARM_ARCH_FLAGS, default -march=native)."""
    arch = os.environ.get("FLEXARM_ARCH_FLAGS", "-march=native").split()
    # -fno-tree-vectorize: see csrc/kernels.h (the short per-step sweeps run faster scalar)
    return ["-O3", "-fno-tree-vectorize", "-std=gnu99", "-Wall", "-Wextra", "-Wno-unused-parameter", *arch]


def generated_ns(folder=GENERATED):
    """Element counts N with a flexarm_nN.c in ``folder``, ascending."""
    return sorted(int(m.group(1)) for p in Path(folder).glob("flexarm_n*.c")
                  if (m := re.fullmatch(r"flexarm_n(\d+)\.c", p.name)))


def _registry(Ns):
    decl = "".join(f'#include "flexarm_n{N}.h"\n' for N in Ns)
    table = ", ".join(f"&flexarm_n{N}_model" for N in Ns)
    return decl + f"""
static const flexarm_model *const flexarm_builtin_models[] = {{{table}}};
const flexarm_model *flexarm_model_get(int N)
{{
    for (size_t i = 0; i < sizeof(flexarm_builtin_models) / sizeof(flexarm_builtin_models[0]); ++i)
        if (flexarm_builtin_models[i]->N == N) return flexarm_builtin_models[i];
    return NULL;
}}
"""


def make_builder(module_name="flexarm._flexarm", gen_dir=GENERATED, Ns=None, csrc_dir=CSRC, relative=False):
    """An FFI builder for the runtime plus the generated kernels of ``Ns`` found in ``gen_dir``.

    ``relative``: source paths relative to the project root, as setuptools requires for ``pip install``.
    """
    gen_dir, csrc_dir = Path(gen_dir), Path(csrc_dir)
    Ns = generated_ns(gen_dir) if Ns is None else list(Ns)
    if not Ns:
        raise ValueError(f"no generated kernels flexarm_nN.c in {gen_dir}")
    ffi = FFI()
    ffi.cdef("\n".join((csrc_dir / f).read_text() for f in CDEF_FILES if (csrc_dir / f).exists()))
    sources = [csrc_dir / f for f in RUNTIME_SOURCES if (csrc_dir / f).exists()]
    sources += [gen_dir / f"flexarm_n{N}.c" for N in Ns]
    sources = [os.path.relpath(p, ROOT) if relative else str(p) for p in sources]
    headers = "".join(f'#include "{h}"\n' for h in ("flexarm.h", "sim.h", "bench.h", "rt.h")
                      if (csrc_dir / h).exists())
    ffi.set_source(module_name, headers + _registry(Ns), sources=sources,
                   include_dirs=[str(csrc_dir), str(gen_dir)], extra_compile_args=compile_flags(),
                   libraries=["m"])
    return ffi


ffibuilder = make_builder(relative=True)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
