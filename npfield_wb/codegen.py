"""CasADi functions compiled to shared libraries, cached on disk by their content."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import casadi as ca

from npfield_wb.errors import NPFieldError


def compile_function(function: ca.Function, folder: str | Path, flags=("-O3",)) -> ca.Function:
    """C code generation and compilation of a CasADi function, cached on disk.

    The shared library is named after a hash of the function (weights included), so a changed
    function is rebuilt and an unchanged one is loaded again without compiling.

    Args:
        function: the function (it and a name-prefixed copy are generated).
        folder: cache folder.
        flags: compiler flags.

    Returns:
        The compiled function, loaded with `casadi.external`.

    Raises:
        NPFieldError: no C compiler on this machine, or compilation failed.
    """
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise NPFieldError("no C compiler (cc or gcc) found for code generation")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256((function.serialize() + " ".join(flags)).encode()).hexdigest()[:16]
    stem = f"{function.name()}_{digest}"
    library = folder / f"{stem}.so"
    if not library.exists():
        # Processes that compile the same function at once (Ray or pool workers sharing a
        # cache) each write their own source and library, then rename them into place.
        source = f"{stem}_{os.getpid()}.c"
        generator = ca.CodeGenerator(source)
        generator.add(function)
        generator.generate(str(folder) + "/")
        tmp = folder / f"{stem}.so.tmp{os.getpid()}"
        result = subprocess.run(
            [compiler, *flags, "-shared", "-fPIC", str(folder / source), "-o", str(tmp)],
            capture_output=True,
            text=True,
        )
        if result.returncode != 0:
            raise NPFieldError(f"compiling {stem}.c failed: {result.stderr.strip()[:200]}")
        os.replace(folder / source, folder / f"{stem}.c")
        os.replace(tmp, library)
    return ca.external(function.name(), str(library))
