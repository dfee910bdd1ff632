"""Grasp solvers compiled to C with the system compiler, kept in the disk cache (issue 15).

CasADi writes the NLP's functions (objective, constraints and their derivatives) as C
(``generate_dependencies``); the system compiler (``$CC``, else ``cc`` or ``gcc``) builds a
shared library, and IPOPT is then created on it (``nlpsol(name, "ipopt", lib.so)``): about
2 ms to load instead of 80–160 ms to deserialize, and faster evaluations.

A library is kept only if it computes bit for bit what the serialized solver computes:
after compiling, every generated function is evaluated on random inputs through the
library and through CasADi's own virtual machine, and one differing bit discards it (the
grasp NLP is chaotic in the last bit, and results must not depend on the cache). The
flags keep IEEE arithmetic (no fast-math, no fused multiply-add contraction). The
library's SHA-256 is kept beside it and checked before it is loaded; a library that
fails the check is removed, and the serialized form is used.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
"""Compiler flags: optimized, but IEEE-faithful."""
FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
"""What IPOPT calls, each checked against the serialized solver."""
CHECK_POINTS = 6
"""Random inputs per function in the bit-for-bit check."""


def compiler() -> str | None:
    """The C compiler to use, or None when the machine has none."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _lib_path(key: str, scope: str) -> Path:
    from vine_plan import cache

    return cache.entry_path("nlp", key, scope, ".so")


def load(key: str, scope: str, name: str, options: dict):
    """The compiled IPOPT solver of cache key ``key`` (robot ``scope``), or None when there is
    none or its library is not the one that passed the check."""
    from vine_plan import cache

    if not cache.enabled():
        return None
    so = _lib_path(key, scope)
    rec = cache.get("lib", key, scope)
    if rec is None:
        cache.remove("nlp", key, scope, ".so")  # a library without its own record is never loaded
        return None
    if not so.exists():
        return None
    try:
        whole = hashlib.sha256(so.read_bytes()).hexdigest() == rec["sha256"]
    except (OSError, KeyError, TypeError):
        whole = False
    if not whole:
        cache.remove("lib", key, scope)
        cache.remove("nlp", key, scope, ".so")
        return None
    import casadi as ca

    try:
        return ca.nlpsol(name, "ipopt", str(so), options)
    except RuntimeError:
        return None


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal arrays, bit for bit (NaN equal to NaN)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def check(solver, so: Path, seed: int = 0) -> str:
    """Why the library ``so`` does not compute what ``solver`` computes, or ``""``."""
    import casadi as ca

    rng = np.random.default_rng(seed)
    for fname in FUNCTIONS:
        ref = solver.get_function(fname)
        lib = ca.external(fname, str(so))
        for _ in range(CHECK_POINTS):
            args = [rng.normal(size=ref.sparsity_in(i).shape) for i in range(ref.n_in())]
            want, got = ref.call(args), lib.call(args)
            for i, (w, g) in enumerate(zip(want, got, strict=True)):
                if not same_bits(np.array(w), np.array(g)):
                    return f"{fname} output {i} differs from the serialized solver"
    return ""


def _compile_each(cc: str, work: list[tuple[Path, Path]]) -> list[str]:
    """The compiler on every (C file, library), as many at once as there are CPUs; per item, why
    it failed ("" when it did not). An interrupt (Ctrl-C, SIGTERM) kills the compilers at once."""
    import time

    limit = max(1, min(len(work), os.cpu_count() or 1))
    errors, running, todo = [""] * len(work), {}, list(range(len(work)))
    try:
        while todo or running:
            while todo and len(running) < limit:
                i = todo.pop(0)
                c_file, so = work[i]
                log = open(so.with_suffix(".log"), "w+")
                cmd = [cc, *FLAGS, str(c_file), "-o", str(so), "-lm"]
                running[i] = (subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log), log)
            for i, (proc, log) in list(running.items()):
                if proc.poll() is None:
                    continue
                log.seek(0)
                lines = log.read().strip().splitlines()
                log.close()
                errors[i] = "" if proc.returncode == 0 else f"{Path(cc).name} failed: {lines[:1]}"
                del running[i]
            time.sleep(0.02)
    except BaseException:
        for proc, log in running.values():
            proc.kill()
            proc.wait()
            log.close()
        raise
    return errors


def compile_all(items: list[tuple[object, str, str]]) -> list[tuple[bool, str]]:
    """Compile the solvers ``(solver, cache key, scope)`` in parallel into the cache; per item,
    whether it is kept, and why not."""
    from vine_plan import cache

    cc = compiler()
    if cc is None:
        return [(False, "no C compiler")] * len(items)
    out: list[tuple[bool, str]] = []
    top = cache.root()
    top.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=top, prefix=".compile-") as tmp:
        work = []
        cwd = os.getcwd()
        try:
            os.chdir(tmp)  # CasADi writes the C file into the working directory
            for i, (solver, _key, _scope) in enumerate(items):
                c_file = Path(tmp) / f"nlp{i}.c"
                solver.generate_dependencies(c_file.name)
                work.append((c_file, Path(tmp) / f"nlp{i}.so"))
        finally:
            os.chdir(cwd)
        errors = _compile_each(cc, work)
        for (solver, key, scope), (_c, so), err in zip(items, work, errors, strict=True):
            why = err or check(solver, so)
            if why:
                out.append((False, why))
                continue
            dest = _lib_path(key, scope)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(so, dest)
            cache.put("lib", key, {"sha256": hashlib.sha256(dest.read_bytes()).hexdigest(), "flags": FLAGS}, scope)
            out.append((True, ""))
    return out
