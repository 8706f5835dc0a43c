"""Run every benchmark script and merge their figures into benchmarks/results.json.

Each ``benchmarks/bench_*.py`` prints one flat JSON object as its last line of stdout
(figures keyed by name, see benchmarks/README.md). This runner executes them one after the
other (they measure wall time, so never in parallel), merges the objects and writes
``benchmarks/results.json``. ``python benchmarks/run.py bench_core`` runs a subset.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    scripts = sorted(HERE.glob("bench_*.py"))
    if argv:
        scripts = [s for s in scripts if s.stem in argv]
    results_path = HERE / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    failed = []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        proc = subprocess.run([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
        lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
        if proc.returncode != 0 or not lines:
            failed.append(script.name)
            print(proc.stdout)
            continue
        figures = json.loads(lines[-1])
        print(json.dumps(figures, indent=1))
        results.update(figures)
    results_path.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(f"wrote {results_path}")
    if failed:
        print("benchmarks failed: " + ", ".join(failed), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
