"""numba's on-disk kernel cache, keyed on bowsim's sources (``configure``).

Every module that compiles kernels with ``cache=True`` calls :func:`configure` before its
first decorator, so the key is computed, old caches are cleaned and ``NUMBA_CACHE_DIR`` is
set only when kernels are first needed, not when ``bowsim_core`` is imported.
"""

import hashlib
import os
import sys
import time
from pathlib import Path

_configured = False
_compiled = False  # whether this process compiled a bowsim kernel (`compiled_here`)
_watching = False


def cache_root() -> Path:
    """Return the directory where the kernel caches live.

    That is ``.cache/numba`` inside the source checkout that holds this package (with the venv
    and the colcon build, so a checkout keeps all it makes), or, for an installed package,
    ``$XDG_CACHE_HOME/bowsim/numba``.
    """
    checkout = Path(__file__).resolve().parents[1]
    if (checkout / "pyproject.toml").is_file() and os.access(checkout, os.W_OK):
        return checkout / ".cache" / "numba"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "bowsim" / "numba"


def configure() -> None:
    """Point numba's on-disk cache at a directory keyed on what its machine code depends on.

    numba checks only the file of each jitted function when it loads a cached kernel, not the
    functions compiled into it from other modules (the step loops inline `fftconv`, `friction`
    and `body`), so an edit there would leave stale machine code. The key is the source of every
    module here, plus what numba itself keys its cache files on: the sources' path, the Python
    and the numba version. So any source change starts a fresh cache, and the warm-up marker
    (`bowsim_core.model.warmup`) in it speaks for exactly the kernels numba will load. Caches
    of other keys older than a week are removed. An explicit NUMBA_CACHE_DIR is respected.
    """
    global _configured
    _watch_compiles()
    if _configured or "NUMBA_CACHE_DIR" in os.environ:
        return
    _configured = True
    from importlib.metadata import PackageNotFoundError, version

    digest = hashlib.sha256()
    here = Path(__file__).resolve().parent  # the bowsim_core package
    try:
        numba_version = version("numba")
    except PackageNotFoundError:
        numba_version = "none"
    digest.update(f"{here}|{sys.version_info[:2]}|{numba_version}".encode())
    for path in sorted(here.rglob("*.py")):
        digest.update(str(path.relative_to(here)).encode())
        digest.update(path.read_bytes())
    root = cache_root()
    cache = root / digest.hexdigest()[:16]
    if not cache.is_dir():
        try:
            cache.mkdir(parents=True, exist_ok=True)
        except OSError:
            return  # read-only home: numba falls back to its default locations
        week_ago = time.time() - 7 * 86400
        for old in root.iterdir():
            if old != cache and old.stat().st_mtime < week_ago:
                for f in old.iterdir():
                    f.unlink(missing_ok=True)
                old.rmdir()
    os.environ["NUMBA_CACHE_DIR"] = str(cache)
    if "numba" in sys.modules:  # imported before us: make it read the variable again
        sys.modules["numba"].core.config.reload_config()


def _watch_compiles() -> None:
    """Record every bowsim kernel numba compiles in this process (not loaded from its cache)."""
    global _watching
    if _watching:
        return
    _watching = True
    from numba.core import event

    class Watch(event.Listener):
        def on_start(self, ev):  # ev.data: {"dispatcher", "args", "return_type"}
            global _compiled
            func = getattr(ev.data["dispatcher"], "py_func", None)
            if (getattr(func, "__module__", None) or "").startswith("bowsim_core"):
                _compiled = True

        def on_end(self, ev):
            pass

    event.register("numba:compile", Watch())


def compiled_here() -> bool:
    """Whether this process compiled any bowsim kernel rather than loading it from the cache.

    A freshly compiled kernel and the same kernel loaded from the cache can differ in the last
    bits of their results, so a process whose kernels all came from the cache runs the same
    machine code as any other process that loads them (`bowsim_core.analysis.sweep`).
    """
    return _compiled
