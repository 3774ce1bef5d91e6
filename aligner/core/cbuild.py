"""The C compile cache every compiled piece of the package shares (the C runtime,
aligner.runtime.c_backend; the glitch screen's running order statistics,
aligner.records.running_ranks; the batch strapdown, aligner.core.ins_kernel; the differential method's generated
per-epoch functions, aligner.core.generated_kernels; the
diagnostics' loops, aligner.diagnostics.compiled; the Python Kalman filter's steps,
aligner.estimators.kalman.steps; the windowed method's JIT, aligner.runtime.casadi_jit):
the compiler, the cache folder, the lock that makes concurrent processes build a library
once, and build(sources, name), which compiles C files shipped with the package into a
cached shared library named by a hash of its sources and flags. Standard library only, in
the bottom layer, so that any layer can build its C."""
from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from importlib import resources
from pathlib import Path

#: the packages holding the C sources: c/ and generated/c, installed as aligner.csrc and
#: aligner.generated_c (setup.py), so they are found the same way in a wheel and a checkout
SOURCE_PACKAGES = ("aligner.csrc", "aligner.generated_c")
#: c/Makefile's language and optimisation flags plus -fPIC -shared. Not -Werror: a newer
#: compiler's new warning must not stop a user's first run (`make -C c check` and
#: tests/test_c_runtime.py build with -Werror -pedantic). -ffp-contract=off: a * b + c is
#: two roundings, never one fused multiply-add, on every compiler (GCC's default in
#: -std=c99 already; clang's is to fuse within an expression), as the numpy paths the
#: compiled ones are held to the bit against round twice.
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-O2", "-ffp-contract=off", "-fPIC", "-shared")
#: the environment variable choosing the instruction set the libraries are built for:
#: "auto" (the default: AVX2 where this machine's x86-64 processor has it), "avx2" or "none"
#: (SSE2, x86-64's baseline)
SIMD_ENV = "ALIGNER_C_SIMD"
SIMD_CHOICES = ("auto", "avx2", "none")
#: the flags of SIMD_CHOICES' "avx2": AVX2 without FMA (-mavx2 does not enable it, and
#: -ffp-contract=off would not fuse anyway), so every operation is the same IEEE operation
#: on wider vectors and the numbers are SSE2's bit for bit (tests/test_build_simd.py)
AVX2_FLAGS = ("-mavx2", "-mno-fma")


def cpu_has_avx2() -> bool:
    """Whether this machine's processor has AVX2: an x86-64 Linux whose /proc/cpuinfo
    lists the flag (elsewhere False: the baseline build)."""
    import platform

    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return "avx2" in line.split(":", 1)[1].split()
    except OSError:
        return False
    return False


def simd_flags() -> tuple[str, ...]:
    """The instruction-set flags of the builds, by $ALIGNER_C_SIMD (SIMD_CHOICES; unset or
    empty: "auto"): AVX2_FLAGS for "avx2", and for "auto" where cpu_has_avx2(); () for
    "none". ValueError naming the variable for any other value."""
    choice = os.environ.get(SIMD_ENV, "").strip().lower() or "auto"
    if choice not in SIMD_CHOICES:
        raise ValueError(f"${SIMD_ENV}={os.environ[SIMD_ENV]!r} is not one of {', '.join(SIMD_CHOICES)} "
                         "(auto: AVX2 where the processor has it; avx2; none: SSE2 only)")
    if choice == "avx2" or (choice == "auto" and cpu_has_avx2()):
        return AVX2_FLAGS
    return ()


def cache_dir() -> Path:
    """Where compiled libraries are cached: $ALIGNER_CACHE_DIR, else
    $XDG_CACHE_HOME/aligner, else ~/.cache/aligner."""
    if os.environ.get("ALIGNER_CACHE_DIR"):
        return Path(os.environ["ALIGNER_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "aligner"


@contextlib.contextmanager
def build_lock(target: Path | str):
    """Held while one process builds `target` (a library in cache_dir()): an exclusive
    lock on target + ".lock" (fcntl.flock; released when the process ends, even killed),
    so that two processes wanting the same library at once (two test workers, two users'
    runs) compile it once: the second waits, then finds it built. Callers check for the
    target again inside the lock, and still write it to a temporary name and os.replace
    it, so a reader outside the lock never sees half a file. Where fcntl is missing
    (Windows) there is no lock: both build, and the atomic rename keeps that correct."""
    try:
        import fcntl
    except ImportError:   # no flock: correct (atomic rename), only not deduplicated
        yield
        return
    with open(f"{target}.lock", "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def compiler(cc: str | None = None) -> str:
    """The C compiler every build uses (the C runtime here, the windowed method's JIT):
    cc if given, else $CC, else gcc."""
    return cc or os.environ.get("CC") or "gcc"


def source_dir(package: str) -> Path:
    """The folder of one of SOURCE_PACKAGES (c/ or generated/c in a checkout,
    site-packages/aligner/csrc or .../generated_c in a wheel).

    RuntimeError if the installed package does not have it (an editable install made
    before the C sources became package data: reinstall)."""
    try:
        return Path(str(resources.files(package)))
    except ModuleNotFoundError as exc:
        raise RuntimeError(f"the installed aligner has no {package} (the C sources): reinstall it "
                           "(pip install -e . in a checkout, or pip install of a current wheel)") from exc


def source_files(sources) -> tuple[list[Path], list[Path]]:
    """(the translation units named in sources, every header of SOURCE_PACKAGES).

    Raises RuntimeError naming a source found in none of the packages."""
    dirs = [source_dir(p) for p in SOURCE_PACKAGES]
    units = []
    for name in sources:
        found = [d / name for d in dirs if (d / name).is_file()]
        if not found:
            raise RuntimeError(f"C source {name!r} is in none of {SOURCE_PACKAGES} ({', '.join(map(str, dirs))}); "
                               "an install without the C sources cannot build the C backend")
        units.append(found[0])
    headers = sorted((h for d in dirs for h in d.glob("*.h")), key=lambda p: p.name)
    return units, headers


def digest(cc: str, units, headers, flags=CFLAGS) -> str:
    """The cache key of a build: a hash of the sources, the headers, the compiler and the
    flags."""
    h = hashlib.sha256()
    for p in list(units) + list(headers):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(" ".join((cc,) + tuple(flags)).encode())
    return h.hexdigest()[:16]



def build(sources, name: str, cc: str | None = None,
          out_dir: Path | None = None) -> Path:
    """Compile the C files `sources` (names in SOURCE_PACKAGES; every header of those
    packages is on the include path) into out_dir/lib<name>-<hash>.so and return its
    path. The hash covers the sources, all the headers, the compiler and the flags
    (CFLAGS and simd_flags()), so an edited file is rebuilt, an unchanged one is loaded
    from the cache (cache_dir()), and a cache shared by machines with and without AVX2
    holds a library for each. A compiler that refuses the SIMD flags gets the baseline
    build instead.

    Raises RuntimeError when no C compiler is found or the compilation fails.
    """
    simd = simd_flags()
    if simd:
        try:
            return _build(sources, name, cc, out_dir, CFLAGS + simd)
        except RuntimeError:
            pass          # a compiler without these flags: the baseline build below
    return _build(sources, name, cc, out_dir, CFLAGS)


def _build(sources, name: str, cc: str | None, out_dir: Path | None, flags: tuple[str, ...]) -> Path:
    """build() with the compiler flags `flags`."""
    units, headers = source_files(sources)
    cc = compiler(cc)
    exe = shutil.which(cc)
    if exe is None:
        raise RuntimeError(
            f"the C backend needs a C compiler to build lib{name}.so on first use, and {cc!r} "
            "was not found: install gcc (e.g. apt-get install gcc), set CC to a C99 compiler, or "
            "point ALIGNER_C_LIBRARY at a prebuilt libaligner_runtime.so (`make c` in a checkout)")
    out_dir = Path(out_dir) if out_dir is not None else cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"lib{name}-{digest(cc, units, headers, flags)}.so"
    if target.exists():
        return target
    with build_lock(target):
        if target.exists():   # another process built it while this one waited
            return target
        fd, tmp = tempfile.mkstemp(suffix=".so.tmp", dir=out_dir)
        os.close(fd)
        try:
            includes = sorted({f"-I{p.parent}" for p in units + headers})
            cmd = [exe, *flags, *includes, *map(str, units), "-o", tmp, "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"building the C library {name} failed ({' '.join(cmd)}):\n{proc.stderr}")
            os.replace(tmp, target)   # atomic: a concurrent reader never sees a half-written file
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return target


def library_path(sources, name: str, env: str) -> Path:
    """The shared library to load: the path in $<env> if set; else the one `make c` builds
    (c/build/lib<name>.so, checkouts only) if it is newer than every source and header;
    else build(sources, name)."""
    if os.environ.get(env):
        return Path(os.environ[env])
    prebuilt = source_dir(SOURCE_PACKAGES[0]) / "build" / f"lib{name}.so"
    if prebuilt.exists():
        units, headers = source_files(sources)
        if prebuilt.stat().st_mtime >= max(p.stat().st_mtime for p in units + headers):
            return prebuilt
    return build(sources, name)


class CompiledLibrary:
    """One compiled helper of the package (the glitch screen's running ranks, the batch
    strapdown, the diagnostics' loops, the Python Kalman filter's steps): `sources` built
    by build() as lib<name> on first use, loaded once per process, with `declare(lib)`
    setting its functions' argtypes and restypes. get() is None when it cannot be built
    (no C compiler, a failed build), and the caller takes its numpy path."""

    def __init__(self, sources, name: str, declare):
        self.sources = tuple(sources)
        self.name = name
        self.declare = declare
        self.lock = threading.Lock()
        self.tried = False
        self.lib: ctypes.CDLL | None = None

    def get(self) -> ctypes.CDLL | None:
        """The loaded library (built or taken from the cache the first time), or None."""
        with self.lock:
            if not self.tried:
                try:
                    lib: ctypes.CDLL | None = ctypes.CDLL(str(build(self.sources, self.name)))
                except (RuntimeError, OSError):
                    lib = None
                if lib is not None:
                    self.declare(lib)
                self.lib, self.tried = lib, True
            return self.lib

    def forget(self) -> None:
        """Drop the loaded (or failed) library, so that the next get() tries to build it
        again (a changed $CC)."""
        with self.lock:
            self.lib, self.tried = None, False


def address(a) -> int:
    """The address of a C-contiguous numpy array's data, for a ctypes c_void_p argument:
    a ctypes view of its buffer (about 1 us), half the cost of ndarray.ctypes.data, which
    the per-call argument building of short compiled calls (one filter segment, one
    second of INS) is dominated by; ndarray.ctypes.data where no writable buffer is there
    (a read-only or empty array)."""
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError, BufferError):
        return a.ctypes.data
