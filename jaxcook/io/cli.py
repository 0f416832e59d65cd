"""The command line's edge, shared by every script in ``train/``, ``cluster/``, ``eval/`` and ``benchmarks/``.

* Argument types with ranges (``positive_int``, ``nonnegative_int``, ``positive_float``, ``fraction``): argparse
  turns their ``ArgumentTypeError`` into ``prog: error: argument --seeds: ...`` and exit status 2.
* :func:`run_script` runs a script's ``main`` and turns the library's own errors (bad layouts, checkpoints,
  data, configs: ``ValueError`` and its subclasses, missing or unreadable files) into one line on stderr and
  exit status 2, without a traceback. ``JAXCOOK_TRACEBACK=1`` re-raises them, for debugging. An interrupt
  ends with status 130 and says that what was saved is kept (runs resume from their last chunk).
* :func:`run_script` also turns on JAX's persistent compilation cache (:func:`enable_compile_cache`): a second
  run of the same command reads its compiled programs back instead of compiling them again. The cache lives in
  ``$JAXCOOK_COMPILE_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxcook/xla``, else ``~/.cache/jaxcook/xla``. Off with
  ``--no-compile-cache`` (any script) or ``JAXCOOK_NO_COMPILE_CACHE=1``; benchmarks that time compiles run with
  ``run_script(main, compile_cache=False)``. A cache JAX is already given (``JAX_COMPILATION_CACHE_DIR``, or
  the test suite's own) is left as it is.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path


def _number(kind, test, what: str):
    def parse(v: str):
        try:
            x = kind(float(v)) if kind is int and "e" in v.lower() else kind(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v!r}") from None
        if kind is int and "e" in v.lower() and float(v) != x:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v!r}")
        if not test(x):
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        return x

    parse.__name__ = what  # argparse names the type in its messages
    return parse


positive_int = _number(int, lambda x: x >= 1, "a positive integer")
nonnegative_int = _number(int, lambda x: x >= 0, "an integer >= 0")
positive_float = _number(float, lambda x: x > 0, "a number > 0")
fraction = _number(float, lambda x: 0 <= x <= 1, "a number in [0, 1]")


def batch_sizes(v: str) -> tuple[int, ...]:
    """An argparse type: comma-separated batch sizes >= 1, sorted and distinct (``"8,32"`` -> ``(8, 32)``)."""
    try:
        out = tuple(sorted({int(x) for x in v.split(",")}))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated batch sizes, got {v!r}") from None
    if not out or out[0] < 1:
        raise argparse.ArgumentTypeError(f"batch sizes must be >= 1, got {v!r}")
    return out


class OneLineParser(argparse.ArgumentParser):
    """A bad argument ends with one line naming it (no usage dump) and exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


NO_COMPILE_CACHE_FLAG = "--no-compile-cache"
NO_COMPILE_CACHE_ENV = "JAXCOOK_NO_COMPILE_CACHE"
COMPILE_CACHE_DIR_ENV = "JAXCOOK_COMPILE_CACHE_DIR"
#: programs that compile faster than this are not written to the cache (JAX's own default is 1 s)
COMPILE_CACHE_MIN_SECONDS = 0.5


def compile_cache_dir() -> Path:
    """Where the scripts keep compiled programs: ``$JAXCOOK_COMPILE_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/jaxcook/xla``, else ``~/.cache/jaxcook/xla``."""
    if os.environ.get(COMPILE_CACHE_DIR_ENV):
        return Path(os.environ[COMPILE_CACHE_DIR_ENV]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "jaxcook" / "xla"


def _env_true(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no", "off")


def enable_compile_cache(enabled: bool = True) -> Path | None:
    """Turn JAX's persistent compilation cache on in :func:`compile_cache_dir` (before anything compiles);
    returns the directory in use, or None when there is none. ``enabled`` False (a benchmark that times its
    compiles, ``--no-compile-cache``) switches JAX's cache off, even one JAX was given. With
    ``$JAXCOOK_NO_COMPILE_CACHE`` set no cache is set up (one JAX was given is left as it is), and JAX's own
    ``JAX_ENABLE_COMPILATION_CACHE=false`` is respected. A directory JAX already has (its
    ``JAX_COMPILATION_CACHE_DIR``, the test suite's) is kept."""
    import jax

    if not enabled:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    if not jax.config.jax_enable_compilation_cache:
        return None
    if jax.config.jax_compilation_cache_dir:
        return Path(jax.config.jax_compilation_cache_dir)
    if _env_true(NO_COMPILE_CACHE_ENV):
        return None
    path = compile_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # an unwritable cache costs only the compiles: say so and go on without it
        print(f"{Path(sys.argv[0]).name}: note: no compilation cache ({path}: {e.strerror})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", COMPILE_CACHE_MIN_SECONDS)
    return path


def run_script(main: Callable[[], object], argv: list[str] | None = None, compile_cache: bool = True) -> None:
    """Run ``main(argv)`` with the errors a user can fix reported in one line (exit status 2), JAX's persistent
    compilation cache on unless ``compile_cache`` is False or the command line says ``--no-compile-cache``
    (taken out of ``argv`` before ``main`` sees it; see :func:`enable_compile_cache`)."""
    prog = Path(sys.argv[0]).name
    argv = list(sys.argv[1:] if argv is None else argv)
    if NO_COMPILE_CACHE_FLAG in argv:
        argv = [a for a in argv if a != NO_COMPILE_CACHE_FLAG]
        compile_cache = False
    enable_compile_cache(compile_cache)
    try:
        main(argv)
    except SystemExit as e:
        if e.code in (0, None) and ("-h" in argv or "--help" in argv):
            print(f"\n{NO_COMPILE_CACHE_FLAG}: do not use the compilation cache ({compile_cache_dir()}; "
                  f"also {NO_COMPILE_CACHE_ENV}=1)")
        raise
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; everything saved so far is kept (run the same command to resume)",
              file=sys.stderr)
        sys.exit(130)
    except (ValueError, OSError) as e:
        if os.environ.get("JAXCOOK_TRACEBACK"):
            raise
        message = " ".join(line.strip() for line in str(e).splitlines() if line.strip()) or type(e).__name__
        if isinstance(e, OSError) and e.filename and str(e.filename) not in message:
            message = f"{e.filename}: {message}"
        print(f"{prog}: error: {message}", file=sys.stderr)
        sys.exit(2)
