"""Compile the numba kernels (simulator, classifier) in a child process, so every run uses
cached code.

Why: with ``fastmath`` contraction and reassociation on (``config.FASTMATH``), the machine code
numba runs right after compiling a kernel and the code it later loads from its on-disk cache
differ in the last bit of some results (measured: 8e-16 N in the bridge force from sample 1;
with both flags off the two agree, but the kernels are 1.5-2x slower). A process that compiled
the kernels itself would then not reproduce, bit for bit, a run of a process that loaded them.
So the first `Simulator` of a cache (``NUMBA_CACHE_DIR``, keyed on the sources by
`bowsim_core.__init__`) runs ``python -m bowsim_core.warmup`` once, which compiles and caches
every model variant, and then loads the kernels from the cache like every later process.
A lock file makes concurrent first users wait for one warm-up.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
from pathlib import Path

MARKER = ".bowsim-compiled"
_CHILD = "BOWSIM_WARMUP_CHILD"


def ensure_compiled() -> None:
    """Run the warm-up child once per kernel cache (no-op when the cache is already warm)."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache or os.environ.get(_CHILD) or os.environ.get("NUMBA_DISABLE_JIT", "0") != "0":
        return
    marker = Path(cache) / MARKER
    if marker.exists():
        return
    with open(Path(cache) / ".bowsim-warmup.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # concurrent first users wait for one warm-up
        if not marker.exists():
            proc = subprocess.run([sys.executable, "-m", "bowsim_core.warmup"],
                                  env=dict(os.environ, **{_CHILD: "1"}),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            if proc.returncode == -signal.SIGINT:  # Ctrl-C: the next first user compiles
                raise KeyboardInterrupt("interrupted while compiling the numba kernels")
            if proc.returncode != 0:  # compile in-process instead; only bit-reproducibility is lost
                print(f"bowsim: kernel warm-up failed:\n{proc.stderr}", file=sys.stderr)


def main() -> int:
    """Compile and cache every kernel variant by short runs, then write the marker."""
    import dataclasses

    import numpy as np

    from bowsim_core import classifier
    from bowsim_core.params import ModelParams
    from bowsim_core.simulator import non_finite_fields, simulate

    base = ModelParams()
    full = dataclasses.replace(base, features=dataclasses.replace(
        base.features, body="modal_2d", dual_polarization=True, hair_longitudinal=True,
        stick_modes=True))
    rigid = dataclasses.replace(base, features=dataclasses.replace(base.features, body="rigid"))
    for params in (base, rigid, full):
        non_finite_fields(simulate(params, 0.01, 0.05, 0.4, 0.1).output)  # decimator too
    n = int(0.01 * base.numerics.fs)
    for params in (base, full):  # moving bow (§4.5)
        simulate(params, 0.01, 0.05, 0.4, np.linspace(0.1, 0.11, n))
    classifier.warm_up()
    (Path(os.environ["NUMBA_CACHE_DIR"]) / MARKER).write_text("kernels compiled\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
