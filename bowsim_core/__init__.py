"""bowsim_core: ROS-free numerics of the bowsim bowed-string simulator.

The McIntyre-Schumacher-Woodhouse waveguide model of the seed paper (Mansour, Woodhouse &
Scavone 2013) as specified in shared/design/physics-model.md ("the spec"). This package never
imports rclpy; the ROS 2 nodes in bowsim_nodes are thin adapters around it.
"""

import hashlib
import os
import sys
import time
from pathlib import Path

__version__ = "0.1.0"


def _key_numba_cache_on_sources() -> None:
    """Point numba's on-disk cache at a directory keyed on the source of every module here.

    numba checks only the file of each jitted function when it loads a cached kernel, not the
    functions compiled into it from other modules (the step loops inline `fftconv`, `friction`
    and `body`), so an edit there would leave stale machine code. With the key, any source change
    starts a fresh cache. Caches of other source versions older than a week are removed. An
    explicit NUMBA_CACHE_DIR is respected.
    """
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "bowsim" / "numba"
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


_key_numba_cache_on_sources()
