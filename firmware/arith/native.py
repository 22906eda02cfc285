"""The generated C step (``emit_c.c_source``) compiled with the host's C compiler and loaded with
``ctypes``: what ``--arith c`` runs every cycle, and what ``exohil fixed-check`` compares with
the Python integer model.

The library is cached by content: the key hashes the C source, the compiler's path, its
``--version`` line and the flags, so a changed gain, limit, emitter or compiler builds anew and
an unchanged one loads at once. The cache is ``$EXOHIL_CACHE_DIR``, else
``$XDG_CACHE_HOME/exohil``, else ``~/.cache/exohil`` (``c_step/<key>/``); a library is compiled
under a temporary name and renamed into place, so processes that build the same step at the
same time do not see each other's half-written files.

Calling convention (``exohil_step(int32_t *state, uint32_t *counters, const int32_t *in,
int32_t *out)``): the state and the sticky counters are updated in place. :class:`CStep`
takes ctypes arrays of its own types without copying (:meth:`CStep.new_state`,
:meth:`CStep.new_counters`, the loop's path) or Python lists, which it copies in and out (the
golden-vector replays).
"""
from __future__ import annotations

import array
import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from exohil.firmware.arith.emit_c import c_source
from exohil.firmware.arith.program import Program

CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]
#: undefined behaviour (signed overflow, shifts out of range) aborts the process that loads it
SANITIZE = ["-fsanitize=undefined", "-fno-sanitize-recover=all"]
SHARED = ["-shared", "-fPIC"]
#: the compiler ``--arith c`` uses; ``EXOHIL_CC`` names another
DEFAULT_COMPILER = "gcc"
COMPILE_TIMEOUT_S = 120


class CompilerError(RuntimeError):
    """The C compiler is missing or refused the generated source (one line)."""


def first_error(stderr: str) -> str:
    lines = stderr.strip().splitlines() or ["(no message)"]
    return next((line for line in lines if "error" in line), lines[0])


class CStep:
    """The compiled ``exohil_step`` with the Python model's calling convention:
    ``step(state, counters, inputs) -> outputs`` (a tuple of ints)."""

    def __init__(self, library: Path, program: Program, build: "Build | None" = None):
        self.library, self.build = Path(library), build
        self.lib = ctypes.CDLL(str(library))
        self._fn = self.lib.exohil_step          # no argtypes: ctypes arrays pass as pointers, unchecked and
        self._fn.restype = None                  # fast (half the call's cost with them)
        n_state, n_counters = len(program.state), len(program.counters())
        self.State, self.Counters = ctypes.c_int32 * n_state, ctypes.c_uint32 * n_counters
        # inputs and outputs through array.array buffers the C sees: a tuple of ints goes in and
        # comes out by one C loop each (a ctypes array built from 52 ints is 6 µs; this is 1)
        self._in = array.array("i", bytes(4 * len(program.inputs)))
        self._out = array.array("i", bytes(4 * len(program.outputs)))
        self._in_c = (ctypes.c_int32 * len(program.inputs)).from_buffer(self._in)
        self._out_c = (ctypes.c_int32 * len(program.outputs)).from_buffer(self._out)

    def new_state(self) -> ctypes.Array:
        return self.State()

    def new_counters(self) -> ctypes.Array:
        return self.Counters()

    def __call__(self, state, counters, inputs) -> tuple:
        self._in[:] = array.array("i", inputs)   # an int outside int32 is an OverflowError, as in C's caller
        if type(state) is self.State and type(counters) is self.Counters:      # the loop's path: no copies
            self._fn(state, counters, self._in_c, self._out_c)
            return tuple(self._out)
        s, c = self.State(*state), self.Counters(*counters)
        self._fn(s, c, self._in_c, self._out_c)
        state[:], counters[:] = list(s), list(c)
        return tuple(self._out)


@dataclass(frozen=True)
class Build:
    """Where a step's build came from: its cache key, the compiler, the file (a shared library,
    or the Cortex-M4 target's image), and whether this call built it (with the time it took) or
    found it."""
    key: str
    compiler: str
    compiler_version: str
    library: str
    compiled: bool
    compile_ms: float
    flags: tuple

    def summary(self) -> dict:
        return {"key": self.key, "compiler": self.compiler, "compiler_version": self.compiler_version,
                "flags": " ".join(self.flags), "library": self.library, "compiled": self.compiled,
                "compile_ms": round(self.compile_ms, 1)}


def write_source(program: Program, workdir: Path) -> Path:
    """The generated C step in ``workdir`` (created if needed)."""
    workdir.mkdir(parents=True, exist_ok=True)
    source = workdir / f"{program.name}_step.c"
    source.write_text(c_source(program))
    return source


def find_compiler(compiler: str | None = None) -> str:
    """The compiler's path (``compiler``, else ``$EXOHIL_CC``, else gcc); a missing one is one line."""
    name = compiler or os.environ.get("EXOHIL_CC") or DEFAULT_COMPILER
    path = shutil.which(name)
    if path is None:
        raise CompilerError(f"C compiler {name!r} not found: --arith c compiles the generated step with it "
                            f"(bash scripts/setup.sh installs gcc; EXOHIL_CC names another)")
    return path


def has_compiler(compiler: str | None = None) -> bool:
    try:
        find_compiler(compiler)
    except CompilerError:
        return False
    return True


def _compile(compiler: str, flags: list[str], source: Path, library: Path) -> None:
    done = subprocess.run([compiler, *flags, *SHARED, "-o", str(library), str(source)],
                          capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
    if done.returncode != 0:
        raise CompilerError(f"{Path(compiler).name} refused {source}: {first_error(done.stderr)}")


def build_host_step(program: Program, workdir: Path, compiler: str = DEFAULT_COMPILER,
                    sanitize: bool = False) -> CStep:
    """Generate the C step in ``workdir``, compile it there (``CFLAGS``, -Werror; with
    ``sanitize`` also UBSan, which aborts on undefined behaviour) and load it (no cache)."""
    path = find_compiler(compiler)
    source = write_source(program, workdir)
    library = workdir / f"lib{program.name}_step.so"
    _compile(path, CFLAGS + (SANITIZE if sanitize else []), source, library)
    return CStep(library, program)


def cache_dir() -> Path:
    """Where compiled steps are kept (see the module's docstring)."""
    if os.environ.get("EXOHIL_CACHE_DIR"):
        return Path(os.environ["EXOHIL_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "exohil"


def _version(compiler: str) -> str:
    done = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30)
    return (done.stdout.splitlines() or ["unknown"])[0].strip()


def cached_artifact(kind: str, sources: dict[str, str], compiler: str, flags: list[str], name: str, build,
                    cache: Path | None = None) -> Build:
    """``name`` built by ``build(folder, path)`` from ``sources`` (file name -> text), from the
    cache (``cache_dir()/kind/KEY/``) when it holds the same sources built by the same compiler
    with the same flags. Every builder works in a temporary folder of its own and renames its
    files into place (atomic: a process sees all of a file or nothing)."""
    version = _version(compiler)
    key = hashlib.sha256("\0".join([*(f"{n}\0{t}" for n, t in sorted(sources.items())), compiler, version,
                                     *flags]).encode()).hexdigest()[:20]
    folder = (cache or cache_dir()) / kind / key
    artifact = folder / name
    compiled, started = False, time.perf_counter()
    if not artifact.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise CompilerError(f"C step cache {folder}: cannot create: {err.strerror} "
                                f"(EXOHIL_CACHE_DIR names another folder)") from None
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            for file_name, text in sources.items():
                (Path(tmp) / file_name).write_text(text)
            build(Path(tmp), Path(tmp) / name)
            for file_name in sources:
                os.replace(Path(tmp) / file_name, folder / file_name)
            os.replace(Path(tmp) / name, artifact)
        compiled = True
    return Build(key, compiler, version, str(artifact), compiled, 1000 * (time.perf_counter() - started), tuple(flags))


def cached_step(program: Program, compiler: str | None = None, cache: Path | None = None) -> CStep:
    """The step of ``program`` compiled with the host compiler, from the cache when it holds the
    same source built by the same compiler with the same flags; ``.build`` says which."""
    path = find_compiler(compiler)
    source = f"{program.name}_step.c"
    build = cached_artifact("c_step", {source: c_source(program)}, path, CFLAGS, f"lib{program.name}_step.so",
                            lambda folder, library: _compile(path, CFLAGS, folder / source, library), cache)
    return CStep(Path(build.library), program, build)
